"""build: the whole pipeline on synth scenes, local photos and the test wiki; resume; Ray."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest

from doppel_data.errors import DoppelError
from doppel_data.stages.build import runner as build
from tests.helpers import (
    ENV,
    answering,
    cli,
    command,
    landmarks,
    refused,
    run_stage,
    snapshot,
    unchanged_outside,
)
from tests.mediawiki import fixture
from tests.mediawiki.wiki import LocalWiki

TOML = (  # easy scenes (difficulty 0): every planted pair is found
    "[synth]\nviews = 4\ndifficulty = 0.0\nwidth = 320\n\n[mine-pairs]\nmax_num_features = 1024\n\n"
    "[flip]\nmax_pairs = 6\n"
)


def marker_times(out: Path) -> dict[str, float]:
    return {
        str(p.relative_to(out)): p.stat().st_mtime_ns
        for p in sorted(out.glob("scenes/*/.doppel/*.json"))
    }


def test_a_build_that_fails_everywhere_says_why(tmp_path: Path) -> None:
    """The wiki is there but fails every request (HTTP 500, after its retries): the last
    lines count the failures by stage and by reason, and the exit code is the failure's
    (3), not split's complaint about no scenes. (A wiki that is not there at all ends the
    build before any scene: tests/test_http.py.)"""
    rows = [(f"s{i}", f"Category:Place {i}", "train") for i in range(12)]
    lm = landmarks(tmp_path / "lm.csv", rows)
    with answering(500) as wiki:
        (tmp_path / "b.toml").write_text(
            f'[crawl]\napi_url = "{wiki}/w/api.php"\ncontact = "tests@example.org"\nretries = 1\n'
        )
        proc = cli(
            "build",
            str(lm),
            "--config",
            str(tmp_path / "b.toml"),
            "--out",
            str(tmp_path / "out"),
            timeout=300,
        )
    assert proc.returncode == 3, proc.stderr[-3000:]
    tail = proc.stderr[proc.stderr.index("12/12 scenes failed") :]
    assert "12/12 scenes failed (12 at source):" in tail
    assert "12x " in tail and "still failing after 1 retries (HTTP 500)" in tail
    assert "... and 2 more scenes" in tail and "pairs.parquet" not in tail
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_local_build_resumes_and_reports_failures(tmp_path: Path, shared_data: Path) -> None:
    lm = landmarks(
        tmp_path / "lm.csv",
        [
            ("sa", "synth:1", "train"),
            ("sb", "synth:2", "train"),
            ("sc", "synth:3", "test"),
            ("photos", f"folder:{shared_data / 'lightglue'}", "train"),
            ("broken", f"folder:{tmp_path / 'nowhere'}", "train"),
        ],
    )
    (tmp_path / "b.toml").write_text(TOML)
    cmd = command(
        "build",
        str(lm),
        "--config",
        str(tmp_path / "b.toml"),
        "--out",
        str(tmp_path / "out"),
        "--workers",
        "2",
    )
    first = subprocess.run(cmd, capture_output=True, text=True)
    assert first.returncode == 2, first.stderr  # the failure's own exit code (a bad folder)
    assert "1/5 scenes failed (1 at source)" in first.stderr
    assert "broken: source failed" in first.stderr
    assert "Traceback" not in first.stderr
    out = tmp_path / "out"
    summary = json.loads((out / "build.json").read_text())
    assert summary["failed"] == ["broken"]
    assert [r["stage"] for r in summary["scenes"]["sa"]] == ["source", "mine-pairs", "flip"]
    assert [r["stage"] for r in summary["scenes"]["sc"]] == [
        "source",
        "mine-pairs",
    ]  # no flips in test
    assert (out / "report" / "index.html").is_file()
    assert len(pd.read_parquet(out / "manifest" / "test.parquet")) > 0
    before = marker_times(out)
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert again.returncode == 2
    assert marker_times(out) == before  # nothing redone
    assert "split, validate and report are up to date" in again.stderr
    (tmp_path / "b.toml").write_text(TOML.replace("max_pairs = 6", "max_pairs = 4"))
    subprocess.run(cmd, capture_output=True, text=True)
    after = marker_times(out)
    changed = {k for k in after if after[k] != before.get(k)}
    assert changed == {
        "scenes/sa/.doppel/flip.json",
        "scenes/sb/.doppel/flip.json",
        "scenes/photos/.doppel/flip.json",
    }


ray = pytest.importorskip("ray", reason="Ray is an optional extra (pip install doppel-data[ray])")


@pytest.fixture(scope="module")
def ray_cluster():
    ray.init(
        address="local",  # our own, not a cluster another test runs on this machine
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": {"DOPPEL_DATA_SLEEP_SCALE": "0.1"}},
    )
    yield
    ray.shutdown()


def names(root: Path) -> list[str]:
    """Output files, leaving out markers and COLMAP's database files."""
    skip = (".db", ".db-wal", ".db-shm")
    files = (p for p in root.rglob("*") if p.is_file() and ".doppel" not in p.parts)
    return sorted(str(p.relative_to(root)) for p in files if not p.name.endswith(skip))


@pytest.mark.slow
def test_ray_build_writes_the_same_files_as_local(ray_cluster, tmp_path: Path) -> None:
    lm = landmarks(tmp_path / "lm.csv", [("ra", "synth:5", "train"), ("rb", "synth:6", "test")])
    (tmp_path / "b.toml").write_text(TOML)
    outs = {}
    for executor in ("local", "ray"):
        cfg = build.BuildConfig(
            landmarks=lm, config=tmp_path / "b.toml", executor=executor, mine_cpus=1
        )
        run_stage("build", cfg, tmp_path / executor)
        outs[executor] = tmp_path / executor
    local, remote = outs["local"], outs["ray"]
    assert names(local) == names(remote)
    for scene in ("ra", "rb"):
        a = (local / "scenes" / scene / "images.parquet").read_bytes()
        assert a == (remote / "scenes" / scene / "images.parquet").read_bytes()
        pa_ = pd.read_parquet(local / "scenes" / scene / "pairs.parquet").set_index(
            ["image_a", "image_b"]
        )
        pb_ = pd.read_parquet(remote / "scenes" / scene / "pairs.parquet").set_index(
            ["image_a", "image_b"]
        )
        assert pa_.index.equals(pb_.index)
        close = (pa_["n_inliers"] - pb_["n_inliers"]).abs() <= 0.05 * pa_["n_inliers"] + 2
        assert close.mean() >= 0.97  # RANSAC tolerance, as in test_mine


@pytest.mark.slow
def test_ray_crawls_keep_politeness_cluster_wide(
    ray_cluster, wiki: LocalWiki, tmp_path: Path
) -> None:
    lm = landmarks(
        tmp_path / "lm.csv",
        [
            ("north", fixture.NORTH, "train"),
            ("south", fixture.SOUTH, "train"),
            ("east", fixture.EAST, "test"),
        ],
    )
    (tmp_path / "b.toml").write_text("[crawl]\nwidth = 250\n[mine]\nmax_num_features = 512\n")
    wiki.set_rules(
        [{"match": "#^/api\\.php#", "do": "status", "status": 429, "retry_after": "10", "times": 1}]
    )
    cfg = build.BuildConfig(
        landmarks=lm,
        config=tmp_path / "b.toml",
        executor="ray",
        api_url=wiki.api_url,
        contact="tests@example.org",
        mine_cpus=1,
    )
    # east has one image (mining needs two); the crawled photos make no pairs to report
    with pytest.raises(DoppelError):
        run_stage("build", cfg, tmp_path / "out")
    summary = json.loads((tmp_path / "out" / "build.json").read_text())
    assert summary["failed"] == ["east"]
    assert summary["permits"]["api"] <= 1 and 1 <= summary["permits"]["downloads"] <= 2
    seen = wiki.requests_seen()
    i429 = next(i for i, r in enumerate(seen) if r["rule"] == "status")
    after = [r["t"] for r in seen[i429 + 1 :]]
    assert after and min(after) - seen[i429]["t"] >= 10 * 0.1 * 0.9  # every worker paused
    north = pd.read_parquet(tmp_path / "out" / "scenes" / "north" / "images.parquet")
    assert (north["status"] == "ok").sum() > 100
    assert os.path.isfile(tmp_path / "out" / "scenes" / "south" / "pairs.parquet")


def _peaks(gate) -> dict[tuple[str, str], int]:
    """Most holders at once of each (kind, host) under 8 threads per pair."""
    import threading
    import time

    held: dict = {}
    peak: dict = {}
    lock = threading.Lock()

    def work(kind: str, host: str) -> None:
        with gate.api(host) if kind == "api" else gate.download(host):
            with lock:
                held[kind, host] = held.get((kind, host), 0) + 1
                peak[kind, host] = max(peak.get((kind, host), 0), held[kind, host])
            time.sleep(0.02)
            with lock:
                held[kind, host] -= 1

    threads = [
        threading.Thread(target=work, args=(k, h))
        for k in ("api", "download")
        for h in ("a.example", "b.example")
        for _ in range(8)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return peak


@pytest.mark.slow
def test_local_pool_and_ray_gates_grant_the_same_limits_per_host(ray_cluster) -> None:
    from doppel_data.stages.build import backends
    from doppel_data.web.gates import LocalGate

    want = {("api", h): 1 for h in ("a.example", "b.example")}
    want |= {("download", h): 2 for h in ("a.example", "b.example")}
    threads = _peaks(LocalGate.for_threads(2))
    manager = backends._Manager()
    manager.start()
    try:
        pool = _peaks(LocalGate(manager.Permits(2)))
    finally:
        manager.shutdown()
    actor = backends.start_ray_permits(2)
    try:
        cluster = _peaks(backends.ray_gate())
    finally:
        ray.kill(actor)
    assert threads == pool == cluster == want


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


FAST_ENV = {**os.environ, **ENV}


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
        command(*args),
        cwd=tmp_path,
        env=FAST_ENV,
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


def test_build_help_names_its_sections() -> None:
    proc = cli("build", "--help")
    text = "".join(proc.stdout.split())  # wrapped anywhere, "mine-pairs" too
    assert "colmap,crawl,megascenes,synth,mine-pairs,flip,megadepth,split,report" in text
    assert "(overrides[crawl])" in text


@pytest.mark.parametrize(
    ("toml", "words"),
    [
        (
            '[mine-pairs]\nmax_image_size = "800"\n',
            ["--config [mine-pairs]: max_image_size: expected an integer, got '800'"],
        ),
        ("[synth]\nwidht = 320\n", ["--config [synth]: widht: unknown option"]),
        ("[flip]\nmax_pairs = -3\n", ["--config [flip]: max_pairs -3: must be at least"]),
        ("[colmap]\nmax_num_features = 1.5\n", ["[colmap]: max_num_features", "integer"]),
        ('[megadepth]\noverlap = [0.1, "x"]\n', ["[megadepth]: overlap", "a number, got 'x'"]),
        ("[synth]\ndifficulty = true\n", ["[synth]: difficulty: expected a number, got True"]),
    ],
)
def test_a_wrong_toml_value_is_refused_before_any_scene_runs(
    tmp_path: Path, toml: str, words: list[str]
) -> None:
    """The TOML's values are checked by the stages' own types and bounds, up front: one
    line naming the section, the option and the value, exit 2, no scene started."""
    lm = landmarks(tmp_path / "lm.csv", [("a", "synth:1", "train")])
    (tmp_path / "b.toml").write_text(toml)
    proc = cli("build", lm, "--config", tmp_path / "b.toml", "--out", tmp_path / "out")
    refused(proc, 2, *words)
    assert not (tmp_path / "out" / "scenes").exists()


def test_on_a_cluster_a_large_scenes_mining_is_sharded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Above SHARD_ABOVE photos the build's mine-pairs unit spreads the scene over the
    cluster (--executor ray); at or below it, and for other stages, the unit stays one task.
    The settings, and so the marker, are the same either way."""
    from doppel_data.config import fingerprint
    from doppel_data.scene.folder import Scene
    from doppel_data.stages.build import tasks

    proc = cli("synth", "--scene", "big", "--views", 3, "--width", 96, "--out", tmp_path)
    assert proc.returncode == 0, proc.stderr
    scene = Scene(tmp_path / "big")
    row = {"scene": "big", "category": "synth:1", "split": "train"}
    _, config = tasks.unit_stage(row, "mine-pairs", {})
    monkeypatch.setattr(tasks, "SHARD_ABOVE", 6)  # the scene has 6 photos
    assert tasks.shard_large("mine-pairs", config, scene).executor == "local"
    monkeypatch.setattr(tasks, "SHARD_ABOVE", 5)
    sharded = tasks.shard_large("mine-pairs", config, scene)
    assert sharded.executor == "ray" and fingerprint(sharded) == fingerprint(config)
    _, flip = tasks.unit_stage(row, "flip", {})
    assert tasks.shard_large("flip", flip, scene) is flip
