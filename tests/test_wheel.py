"""The wheel, installed into a fresh environment, works outside the checkout."""

from __future__ import annotations

import subprocess
import sys
import venv
from pathlib import Path

import pytest

from tests.helpers import cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_install_runs_help_and_a_synth_build_outside_the_checkout(tmp_path: Path) -> None:
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", tmp_path / "dist", ROOT],
        check=True,
        capture_output=True,
    )
    wheel = next((tmp_path / "dist").glob("doppel_data-*.whl"))
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    site = Path(
        subprocess.run(
            [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    subprocess.run([*pip, "install", "--no-deps", "--target", site, wheel], check=True)
    # the dependencies come from this interpreter's site-packages, never the checkout itself
    deps = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    (site / "deps.pth").write_text("\n".join(deps) + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()

    where = subprocess.run(
        [python, "-c", "import doppel_data; print(doppel_data.__file__)"],
        cwd=work,
        capture_output=True,
        text=True,
        check=True,
    )
    assert where.stdout.startswith(str(site))
    assert cli("build", "--help", python=python, cwd=work).returncode == 0
    listed = subprocess.run(
        [
            python,
            "-c",
            "from doppel_data.labels.landmarks import read_landmarks as r; print(len(r(None)))",
        ],
        cwd=work,
        capture_output=True,
        text=True,
        check=True,
    )
    assert int(listed.stdout) >= 30  # the packaged list, found from any folder
    (work / "lm.csv").write_text("scene,category,split\nwa,synth:1,train\nwb,synth:2,test\n")
    (work / "b.toml").write_text(
        "[synth]\nviews = 5\ndifficulty = 0.0\nwidth = 320\n[colmap]\nmax_num_features = 1024\n"
        "[flip]\nmax_pairs = 4\n"
    )
    out = cli("build", "lm.csv", "--config", "b.toml", "--out", "data", python=python, cwd=work)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (work / "data" / "report" / "index.html").is_file()
