"""Shared fixtures, each built once a run and read-only (copy before changing one): the real
MediaWiki on loopback, mined synth scenes and their split, and the photos in ../shared/data.

The suite runs in parallel (pytest-xdist, dev/test.sh): folders are built once for all
workers (:func:`_built_once`), and every test that needs the wiki or a Ray cluster runs on
one worker (the ``xdist_group`` they get below), which starts it once.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from doppel_data.stages.flip import runner as flip
from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.sources import synth
from tests.helpers import cli, jpeg, run_stage
from tests.mediawiki import fixture
from tests.mediawiki.wiki import LocalWiki, available

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ONE_WORKER = {"wiki", "wiki_server", "ray_cluster"}  # fixtures that hold a server
# modules whose module-scoped fixtures are costly: each runs on one worker, built once
ONE_MODULE = {"test_megadepth.py", "test_report.py"}
# synth photos at 320 px: SIFT 2.7x faster than at the default 640, and still every planted
# mislabel flagged and every pair verified (the tests' margins hold). Not where flips must
# verify: a mirrored pair has 15 inliers (the threshold) at 640 px, 10 at 400
W = 320


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test that uses the wiki needs MediaWiki: mark it, so that the quick tier leaves it.
    Tests of the wiki or of a Ray cluster share one worker, so each server starts once.
    The longest go first (torch, then slow, then the servers' group), so that no worker is
    left with a long test at the end while the other idles."""
    for item in items:
        used = set(getattr(item, "fixturenames", ()))
        if used & {"wiki", "wiki_server"}:
            item.add_marker(pytest.mark.mediawiki)
        if used & ONE_WORKER:
            item.add_marker(pytest.mark.xdist_group("servers"))
        elif item.path.name in ONE_MODULE:
            item.add_marker(pytest.mark.xdist_group(item.path.name))

    def weight(item: pytest.Item) -> int:
        if item.get_closest_marker("torch"):
            return 0
        if item.get_closest_marker("slow"):
            return 1
        return 2 if item.get_closest_marker("xdist_group") else 3

    items.sort(key=weight)


def _built_once(factory: pytest.TempPathFactory, name: str, build: Callable[[Path], None]) -> Path:
    """``<run's temp>/<name>``, built by whichever worker asks first; the others wait for it.
    A folder is complete once its ``.built`` file exists (a build that failed is redone)."""
    base = factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # the workers' folders sit side by side in the run's folder
    target = base / "shared" / name
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.parent / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (target / ".built").is_file():
            shutil.rmtree(target, ignore_errors=True)
            target.mkdir()
            build(target)
            (target / ".built").touch()
    return target


@pytest.fixture(scope="session", autouse=True)
def _own_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Caches outside a dataset (split's dHashes) go to the worker's temp folder, never the
    user's home; the CLI run in a child process inherits it."""
    before = os.environ.get("XDG_CACHE_HOME")
    folder = tmp_path_factory.mktemp("xdg-cache")
    os.environ["XDG_CACHE_HOME"] = str(folder)
    yield folder
    if before is None:
        del os.environ["XDG_CACHE_HOME"]
    else:
        os.environ["XDG_CACHE_HOME"] = before


@pytest.fixture(scope="session")
def wiki_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalWiki]:
    if not available():
        if os.environ.get("DOPPEL_REQUIRE_WIKI"):
            pytest.fail("MediaWiki is not installed but DOPPEL_REQUIRE_WIKI is set")
        pytest.skip("MediaWiki and PHP are not installed (see README: test set-up)")
    root = tmp_path_factory.mktemp("wiki")
    wiki = LocalWiki(root)
    fixture.build(wiki, root / "work")
    wiki.start()
    yield wiki
    wiki.stop()


@pytest.fixture
def wiki(wiki_server: LocalWiki) -> LocalWiki:
    """The session's wiki with no failure rules, no lag and an empty request log."""
    wiki_server.set_rules([])
    wiki_server.set_lag(0, 0)
    wiki_server.clear_log()
    return wiki_server


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not there")
    return SHARED_DATA


@pytest.fixture(scope="session")
def megascenes_bucket(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A MegaScenes-shaped bucket of the shared photos (tests/bucket.py), built once."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not there")
    from tests import bucket

    return _built_once(tmp_path_factory, "megascenes", lambda root: bucket.build(root, SHARED_DATA))


@pytest.fixture
def server(megascenes_bucket: Path) -> Iterator[Any]:
    """The test bucket served over HTTP on 127.0.0.1 (tests/bucket.py's BucketServer)."""
    from tests.bucket import BucketServer

    s = BucketServer(megascenes_bucket)
    s.start()
    yield s
    s.stop()


@pytest.fixture
def copy(megascenes_bucket: Path, tmp_path: Path) -> Path:
    """A copy of the test bucket, free to break."""
    root = tmp_path / "bucket"
    shutil.copytree(megascenes_bucket, root)
    return root


def _mine_arch(root: Path) -> None:
    scene = run_stage(
        "synth",
        synth.SynthConfig(scene="arch", seed=1, views=6, mislabel=2, difficulty=0.0, width=W),
        root / "scenes",
    )
    run_stage("mine-pairs", mine.MineConfig(), scene)


@pytest.fixture(scope="session")
def mined_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One synth scene of two facades, 12 images each, two of them filed under the wrong
    side, mined with the default settings: ``<shared>/scenes/arch``."""
    return _built_once(tmp_path_factory, "mined", _mine_arch) / "scenes" / "arch"


def _mine_2048(root: Path) -> None:
    scene = run_stage(
        "synth", synth.SynthConfig(scene="c", seed=2, views=3, mislabel=1, difficulty=0.0), root
    )
    run_stage("mine-pairs", mine.MineConfig(max_num_features=2048), scene)


@pytest.fixture(scope="session")
def mined_2048(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synth scene of two facades, 3 images each, one filed under the wrong side, mined
    with ``--max-num-features 2048`` (not the default): ``<shared>/colmap/c``."""
    return _built_once(tmp_path_factory, "colmap", _mine_2048) / "c"


SCENES = {"ta": ("train", 1), "tb": ("train", 2), "te": ("test", 3)}


def _mine_dataset(root: Path) -> None:
    scenes = root / "scenes"
    for name, (split, seed) in SCENES.items():
        width = W if split == "test" else 640  # flips (training scenes only) need 640 px
        scene = run_stage(
            "synth",
            synth.SynthConfig(
                scene=name, seed=seed, views=5, mislabel=1, difficulty=0.0, width=width
            ),
            scenes,
        )
        run_stage("mine-pairs", mine.MineConfig(max_num_features=2048), scene)
    for name in ("ta", "tb"):
        run_stage("flip", flip.FlipConfig(max_pairs=10, max_num_features=2048), scenes / name)
    lm = root / "landmarks.csv"
    lm.write_text(
        "scene,category,split\n" + "".join(f"{n},synth:{s},{sp}\n" for n, (sp, s) in SCENES.items())
    )


@pytest.fixture(scope="session")
def synth_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three mined synth scenes (ta, tb: train, with flips; te: test) and their
    ``landmarks.csv``."""
    return _built_once(tmp_path_factory, "ds", _mine_dataset)


def _split(root: Path, dataset: Path) -> None:
    shutil.copytree(dataset, root, symlinks=True, dirs_exist_ok=True)
    (root / ".built").unlink()
    proc = cli(
        "split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "manifest", cwd=root
    )
    assert proc.returncode == 0, proc.stderr


@pytest.fixture(scope="session")
def split_dataset(synth_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synth dataset split by the command (run in its folder, with relative paths) into
    ``manifest``. Copy it whole (``symlinks=True``): the manifest links ``../scenes``."""
    return _built_once(tmp_path_factory, "split", lambda root: _split(root, synth_dataset))


@pytest.fixture
def dataset(split_dataset: Path, tmp_path: Path) -> Path:
    """A copy of the split synth dataset (``scenes``, ``manifest``): free to break."""
    root = tmp_path / "ds"
    shutil.copytree(split_dataset, root, symlinks=True)
    return root


@pytest.fixture
def split_dir(dataset: Path) -> Path:
    """The copy's manifest (its ``data/scenes`` links the copy's scenes)."""
    return dataset / "manifest"


@pytest.fixture
def box(tmp_path: Path) -> Path:
    """A sandbox: photos in ``photos/north`` and ``photos/south``, and a deeper ``A/B`` to aim
    ``--out`` at."""
    jpeg(tmp_path / "photos" / "north" / "n1.jpg", 1)
    jpeg(tmp_path / "photos" / "south" / "s1.jpg", 2)
    (tmp_path / "A" / "B").mkdir(parents=True)
    return tmp_path
