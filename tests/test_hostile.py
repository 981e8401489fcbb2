"""A hostile but fair user: bad input, kills and concurrency, each command run as a subprocess.

Every refusal must be one line naming the offender, with exit 2 (bad input) or 3 (server),
no traceback; nothing may be written outside ``--out``, and nothing already there may change.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from doppel_data.scene import markers

ENV = {**os.environ, "DOPPEL_DATA_SLEEP_SCALE": "0.01", "COLUMNS": "200"}


def cli(
    *args: object,
    cwd: Path | None = None,
    timeout: float = 300,
    umask: int | None = None,
    **popen: object,
) -> subprocess.CompletedProcess:
    pre = (lambda: os.umask(umask)) if umask is not None else None
    return subprocess.run(
        [sys.executable, "-m", "doppel_data.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=ENV,
        timeout=timeout,
        preexec_fn=pre,
        **popen,
    )


def refused(proc: subprocess.CompletedProcess, code: int, *names: str) -> str:
    """The one error line of a refusal, checked: exit code, no traceback, names the offender."""
    assert proc.returncode == code, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("doppel-data ") and ": error: " in ln]
    assert len(errors) == 1 and lines[-1] == errors[0], proc.stderr[-3000:]
    for name in names:
        assert name in errors[0], (name, errors[0])
    return errors[0]


def snapshot(root: Path) -> dict[str, str]:
    """Every entry under ``root`` (links not followed) -> what it is."""
    out = {}
    for path in sorted(root.rglob("*")):
        rel = str(path.relative_to(root))
        if path.is_symlink():
            out[rel] = "link:" + os.readlink(path)
        elif path.is_file():
            out[rel] = hashlib.sha1(path.read_bytes()).hexdigest()
        elif path.is_dir():
            out[rel] = "dir"
        else:
            out[rel] = "special"
    return out


def unchanged_outside(before: dict[str, str], after: dict[str, str], out: str) -> None:
    """Nothing new outside ``out``; nothing that was there (anywhere) changed or went."""
    new = [k for k in after if k not in before and not (k == out or k.startswith(out + "/"))]
    assert not new, new
    changed = [k for k, v in before.items() if after.get(k) != v]
    assert not changed, changed


def jpeg(path: Path, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(path, "JPEG")
    return path


@pytest.fixture
def box(tmp_path: Path) -> Path:
    """A sandbox: photos in ``photos/north``, and a deeper ``A/B`` to aim ``--out`` at."""
    jpeg(tmp_path / "photos" / "north" / "n1.jpg", 1)
    jpeg(tmp_path / "photos" / "south" / "s1.jpg", 2)
    (tmp_path / "A" / "B").mkdir(parents=True)
    return tmp_path


# --- paths that would leave --out ----------------------------------------------------------
@pytest.mark.parametrize(
    ("scene", "says"),
    [
        ("../../esc", "'../../esc'"),
        ("/abs-scene", "'/abs-scene'"),
        ("", "empty"),
        ("..", "'..'"),
        (".hidden", "'.hidden'"),
    ],
)
def test_import_scene_name_cannot_leave_out(box: Path, scene: str, says: str) -> None:
    before = snapshot(box)
    proc = cli("import-folder", "photos", "--scene", scene, "--out", "A/B/out", cwd=box)
    refused(proc, 2, "--scene", says)
    unchanged_outside(before, snapshot(box), "A/B/out")
    assert not (box / "A" / "B" / "out").exists()


def test_build_refuses_a_scene_name_with_dots(box: Path) -> None:
    (box / "lm.csv").write_text("scene,category,split\n../../../x,synth:1,train\n")
    before = snapshot(box)
    proc = cli("build", "lm.csv", "--out", "A/B/out", cwd=box)
    refused(proc, 2, "lm.csv:2", "'../../../x'")
    unchanged_outside(before, snapshot(box), "A/B/out")


def test_build_refuses_a_scene_listed_twice(box: Path) -> None:
    (box / "lm.csv").write_text(
        "scene,category,split\na,synth:1,train\nb,synth:2,test\na,synth:3,test\n"
    )
    refused(cli("build", "lm.csv", "--out", "out", cwd=box), 2, "lm.csv:4", "line 2", "a")


@pytest.mark.parametrize(
    ("text", "says"),
    [
        (b"scene,category,split\na,synth:1,train,extra\n", "more fields"),
        (b"scene,category,split\n\xe9t\xe9,synth:1,train\n", "not UTF-8"),
    ],
)
def test_landmarks_csv_malformed(box: Path, text: bytes, says: str) -> None:
    (box / "lm.csv").write_bytes(text)
    refused(cli("build", "lm.csv", "--out", "out", cwd=box), 2, "lm.csv", says)


def test_import_links_fifos_and_caps(box: Path) -> None:
    """Links out of ROOT, dangling links, FIFOs and /dev/zero are refused one by one."""
    outside = jpeg(box / "secret" / "private.jpg", 3)
    north = box / "photos" / "north"
    (north / "out.jpg").symlink_to(outside)
    (north / "dangling.jpg").symlink_to(box / "nowhere.jpg")
    (north / "zero.jpg").symlink_to("/dev/zero")
    os.mkfifo(north / "fifo.jpg")
    (north / "inside.jpg").symlink_to(north / "n1.jpg")
    (box / "photos" / "south" / "big.jpg").write_bytes(b"\xff" * 2_000_001)
    before = snapshot(box)
    proc = cli(
        "import-folder",
        "photos",
        "--scene",
        "s",
        "--max-mb",
        2,
        "--out",
        "out",
        cwd=box,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    unchanged_outside(before, snapshot(box), "out")
    rows = pd.read_parquet(box / "out" / "s" / "images.parquet").set_index("title")
    reasons = rows["reason"].to_dict()
    assert "outside the import root" in reasons["north/out.jpg"]
    assert "dangling" in reasons["north/dangling.jpg"]
    assert "outside the import root" in reasons["north/zero.jpg"]
    assert "not a regular file" in reasons["north/fifo.jpg"]
    assert "byte cap" in reasons["south/big.jpg"]
    assert rows.loc["north/inside.jpg", "status"] == "ok"
    assert rows.loc["north/n1.jpg", "status"] == "ok"
    private = hashlib.sha1(outside.read_bytes()).hexdigest()
    assert private not in set(rows["sha1"].dropna())


def test_webp_is_converted_on_import(box: Path) -> None:
    rng = np.random.default_rng(4)
    img = Image.fromarray(rng.integers(0, 255, (40, 50, 3), dtype=np.uint8))
    img.save(box / "photos" / "north" / "w.webp", "WEBP", lossless=True)
    proc = cli("import-folder", "photos", "--scene", "s", "--out", "out", cwd=box)
    assert proc.returncode == 0, proc.stderr
    rows = pd.read_parquet(box / "out" / "s" / "images.parquet").set_index("title")
    row = rows.loc["north/w.webp"]
    assert row["status"] == "ok" and row["local_path"].endswith(".png")
    with Image.open(box / "out" / "s" / row["local_path"]) as stored:
        assert stored.format == "PNG"
        assert np.array_equal(np.asarray(stored.convert("RGB")), np.asarray(img))


# --- manifests and exports -----------------------------------------------------------------
@pytest.fixture
def dataset(split_dataset: Path, tmp_path: Path) -> Path:
    """A copy of the mined synth dataset, split into ``manifest`` by the command: free to
    break."""
    root = tmp_path / "ds"
    shutil.copytree(split_dataset, root, symlinks=True)
    return root


def test_manifest_path_with_dots_is_refused(dataset: Path) -> None:
    escape = "scenes/../../../../../../etc/escape.jpg"
    _rewrite(dataset / "manifest" / "test.parquet", lambda df: df.assign(path_a=escape))
    proc = cli("validate", "manifest", cwd=dataset)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert escape in proc.stderr
    before = snapshot(dataset)
    proc = cli("export", "manifest", "--copy", "--out", "export", cwd=dataset)
    refused(proc, 2, "../")
    unchanged_outside(before, snapshot(dataset), "export")
    assert not (dataset / "export" / "images").exists()


def _rewrite(path: Path, edit) -> None:
    """Edit a parquet file through pandas, keeping strings as the stages write them."""
    table = pa.Table.from_pandas(edit(pd.read_parquet(path)), preserve_index=False)
    fields = [
        pa.field(f.name, pa.string()) if f.type == pa.large_string() else f for f in table.schema
    ]
    pq.write_table(table.cast(pa.schema(fields)), path)


@pytest.mark.parametrize(
    "case", ["missing column", "string labels", "truncated", "empty", "unknown image"]
)
def test_split_on_broken_pairs_parquet(dataset: Path, case: str) -> None:
    pairs = dataset / "scenes" / "te" / "pairs.parquet"  # te has no flip (whose marker it feeds)
    where = str(Path("scenes") / "te" / "pairs.parquet")
    if case == "unknown image":  # every pair: whichever split samples names it
        _rewrite(pairs, lambda df: df.assign(image_a="synth:te:ghost"))
        where = "image synth:te:ghost of a pair is not in images.parquet"
    elif case == "missing column":
        _rewrite(pairs, lambda df: df.drop(columns="label"))
    elif case == "string labels":
        _rewrite(pairs, lambda df: df.assign(label=df["label"].astype(str)))
    elif case == "truncated":
        pairs.write_bytes(pairs.read_bytes()[: pairs.stat().st_size // 2])
    else:
        pairs.write_bytes(b"")
    before = snapshot(dataset)
    proc = cli(
        "split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "m2", cwd=dataset
    )
    refused(proc, 2, where)
    unchanged_outside(before, snapshot(dataset), "m2")


def test_undecodable_image_in_leakage_check(dataset: Path) -> None:
    test = pd.read_parquet(dataset / "manifest" / "test.parquet")
    victim = dataset / test["path_a"].iloc[0]  # paths are relative to data/, beside scenes/
    victim.write_bytes(b"not a jpeg")
    (dataset / "scenes" / "phash.parquet").unlink(missing_ok=True)
    proc = cli(
        "split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "m2", cwd=dataset
    )
    refused(proc, 2, victim.name, "leakage check")


def test_validate_without_label_column(dataset: Path) -> None:
    _rewrite(dataset / "manifest" / "train.parquet", lambda df: df.drop(columns="label"))
    proc = cli("validate", "manifest", cwd=dataset)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "train.parquet: column label missing" in proc.stderr


def test_validate_with_malformed_card(dataset: Path) -> None:
    (dataset / "manifest" / "card.json").write_text("{not json")
    proc = cli("validate", "manifest", cwd=dataset)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "card.json: unreadable" in proc.stderr


def test_report_refuses_an_unfinished_manifest(dataset: Path) -> None:
    (dataset / "manifest" / ".doppel" / "split.json").unlink()
    refused(cli("report", "manifest", "--out", "r", cwd=dataset), 2, "split did not finish")


# --- half-done work ------------------------------------------------------------------------
def test_killed_mining_is_not_taken_as_mined(dataset: Path) -> None:
    """mine-pairs killed after it started leaves no marker: split and flip refuse the scene,
    naming the command, even though an older pairs.parquet is still there."""
    scene = dataset / "scenes" / "ta"
    marker = markers.marker_path(scene, "mine-pairs")
    assert marker.is_file() and (scene / "pairs.parquet").is_file()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "doppel_data.cli",
            "mine-pairs",
            str(scene),
            "--max-num-features",
            "1024",
        ],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while marker.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.kill()
    proc.wait()
    assert not marker.exists()
    proc = cli(
        "split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "m2", cwd=dataset
    )
    refused(proc, 2, "ta", "mine-pairs did not finish", "doppel-data mine-pairs")
    refused(cli("flip", scene), 2, "mine-pairs did not finish")
    proc = cli(
        "split",
        "--scenes",
        "scenes",
        "--landmarks",
        "landmarks.csv",
        "--out",
        "m3",
        "--skip-unfinished",
        cwd=dataset,
    )
    assert proc.returncode == 0, proc.stderr
    assert "ta" not in set(pd.read_parquet(dataset / "m3" / "train_flip.parquet")["scene"])


def test_stale_flip_is_refused(dataset: Path) -> None:
    """A flip made before the scene was filtered again is older than its inputs."""
    scene = dataset / "scenes" / "tb"
    votes = (scene / "suspicious.parquet").read_bytes()
    assert cli("filter", scene, "--knn-k", 2).returncode == 0
    assert (scene / "suspicious.parquet").read_bytes() != votes
    proc = cli(
        "split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "m2", cwd=dataset
    )
    refused(proc, 2, "tb", "flip is older than the files it read", "doppel-data flip")


# --- one writer per scene ------------------------------------------------------------------
HOLD = """
import sys, time
from pathlib import Path
from doppel_data.scene.locks import hold
with hold(Path(sys.argv[1]), "mine-pairs"):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def test_second_writer_is_refused_then_waits(tmp_path: Path) -> None:
    scene = tmp_path / "out" / "synth"
    # held for 6 s: the refused command must start and end inside it, on a loaded machine too
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(scene), "6"], env=ENV, stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline().strip() == "held"
    before = snapshot(tmp_path)
    line = refused(cli("synth", "--out", tmp_path / "out", "--views", 2), 2, "--wait")
    assert f"pid {holder.pid} on {socket.gethostname()}" in line and "mine-pairs" in line
    assert snapshot(tmp_path) == before
    t = time.monotonic()
    proc = cli("synth", "--out", tmp_path / "out", "--views", 2, "--wait")
    assert proc.returncode == 0, proc.stderr
    assert holder.wait() == 0 and time.monotonic() - t > 0.5
    assert (scene / "images.parquet").is_file()


def test_two_mine_pairs_on_one_scene(dataset: Path) -> None:
    """The second is refused at once, naming the first; the first ends as if alone."""
    scene = dataset / "scenes" / "te"
    lock = scene / ".doppel" / "lock"
    first = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "doppel_data.cli",
            "mine-pairs",
            str(scene),
            "--max-num-features",
            "1024",
        ],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not (lock.is_file() and lock.read_text()) and time.monotonic() < deadline:
        time.sleep(0.02)
    second = cli("mine-pairs", scene, "--max-num-features", 1024)
    refused(second, 2, f"pid {first.pid}", "mine-pairs", "--wait")
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    with sqlite3.connect(scene / "colmap" / "database.db") as db:
        cameras = db.execute("SELECT COUNT(*) FROM cameras").fetchone()[0]
        images = db.execute("SELECT COUNT(*) FROM images").fetchone()[0]
    assert cameras <= images
    assert markers.read(scene, "mine-pairs") is not None


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path: Path) -> None:
    scene = tmp_path / "out" / "synth"
    dead = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(scene), "60"], env=ENV, stdout=subprocess.PIPE, text=True
    )
    assert dead.stdout.readline().strip() == "held"
    dead.kill()
    dead.wait()
    from doppel_data.scene.locks import lock_path

    assert json.loads(lock_path(scene).read_text())["pid"] == dead.pid  # left behind
    proc = cli("synth", "--out", tmp_path / "out", "--views", 2)
    assert proc.returncode == 0, proc.stderr


def _children(pid: int) -> set[int]:
    out = set()
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        out |= {int(x) for x in task.read_text().split()}
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.slow
def test_killed_build_leaves_no_worker_and_resumes(tmp_path: Path) -> None:
    (tmp_path / "lm.csv").write_text("scene,category,split\na,synth:1,train\nb,synth:2,test\n")
    (tmp_path / "b.toml").write_text("[synth]\ndifficulty = 0.0\nwidth = 320\n")
    args = ["build", "lm.csv", "--workers", "2", "--config", "b.toml", "--out", "out"]
    parent = subprocess.Popen(
        [sys.executable, "-m", "doppel_data.cli", *args],
        cwd=tmp_path,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        locks = [
            p.read_text()
            for p in (tmp_path / "out" / "scenes").glob("*/.doppel/lock")
            if p.is_file()
        ]
        if any(locks):  # a worker holds a scene
            break
        time.sleep(0.05)
    workers = _children(parent.pid)
    assert workers, "the build started no worker"
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 5
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "workers outlived the build by 5 s"
    proc = cli(*args, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((tmp_path / "out" / "build.json").read_text())
    assert summary["failed"] == [] and set(summary["scenes"]) == {"a", "b"}


# --- options, servers, modes ---------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["crawl", "X", "--api-url", "ftp://example.org/w/api.php", "--out", "o"], ["ftp://"]),
        (["crawl", "X", "--api-url", "not a url", "--out", "o"], ["not a url"]),
        (["crawl", "X", "--timeout", "0", "--out", "o"], ["--timeout 0"]),
        (["crawl", "X", "--retries", "-1", "--out", "o"], ["--retries -1"]),
        (["split", "--scenes", "s", "--max-pairs", "-1", "--out", "o"], ["--max-pairs -1"]),
        (["synth", "--width", "1", "--out", "o"], ["--width 1"]),
        (["build", "--executor", "slurm", "--out", "o"], ["--executor slurm"]),
    ],
)
def test_option_out_of_range(tmp_path: Path, args: list[str], names: list[str]) -> None:
    refused(cli(*args, cwd=tmp_path), 2, *names)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["matches", "compare-paper", "validate"])
def test_commands_on_a_folder_that_is_no_manifest(tmp_path: Path, command: str) -> None:
    args = ["--matcher", "colmap"] if command == "matches" else []
    refused(cli(command, tmp_path / "nothing", *args), 2, "nothing")


def test_unresolvable_host_fails_fast(tmp_path: Path) -> None:
    t = time.monotonic()
    proc = cli(
        "crawl",
        "X",
        "--api-url",
        "http://doppel-data-test.invalid/w/api.php",
        "--out",
        "o",
        cwd=tmp_path,
    )
    refused(proc, 3, "doppel-data-test.invalid", "does not resolve")
    assert time.monotonic() - t < 5


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o027, 0o640)])
def test_written_files_honour_the_umask(tmp_path: Path, umask: int, mode: int) -> None:
    assert cli("synth", "--views", 2, "--out", tmp_path, umask=umask).returncode == 0
    scene = tmp_path / "synth"
    for path in [scene / "images.parquet", *scene.glob("images/*"), *scene.glob(".doppel/*")]:
        assert path.stat().st_mode & 0o777 == mode, path


def test_build_help_names_its_sections() -> None:
    proc = cli("build", "--help")
    text = " ".join(proc.stdout.split())
    assert "colmap, crawl, synth, mine-pairs, flip, megadepth, split, report" in text
    assert "(overrides [crawl])" in text
