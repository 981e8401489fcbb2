"""Shared fixtures, each built once a session and read-only (copy before changing one): the
real MediaWiki on loopback, mined synth scenes, and the photos in ../shared/data."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from doppel_data.flip import stage as flip
from doppel_data.mine import stage as mine
from doppel_data.sources import synth
from tests.mediawiki import fixture
from tests.mediawiki.wiki import LocalWiki, available

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test that uses the wiki needs MediaWiki: mark it so that the quick tier leaves it."""
    for item in items:
        if "wiki" in getattr(item, "fixturenames", ()) or "wiki_server" in getattr(
            item, "fixturenames", ()
        ):
            item.add_marker(pytest.mark.mediawiki)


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
def mined_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One synth scene of two facades, 24 images, two of them filed under the wrong side,
    mined with the default settings: ``<tmp>/scenes/arch``."""
    scenes = tmp_path_factory.mktemp("mined") / "scenes"
    scene = synth.run(
        synth.SynthConfig(scene="arch", seed=1, views=6, mislabel=2, difficulty=0.0), scenes
    )
    mine.run(mine.MineConfig(), scene)
    return scene


SCENES = {"ta": ("train", 1), "tb": ("train", 2), "te": ("test", 3)}


@pytest.fixture(scope="session")
def synth_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ds")
    scenes = root / "scenes"
    for name, (_, seed) in SCENES.items():
        scene = synth.run(
            synth.SynthConfig(scene=name, seed=seed, views=5, mislabel=1, difficulty=0.0), scenes
        )
        mine.run(mine.MineConfig(max_num_features=2048), scene)
    for name in ("ta", "tb"):
        flip.run(flip.FlipConfig(max_pairs=10, max_num_features=2048), scenes / name)
    lm = root / "landmarks.csv"
    lm.write_text(
        "scene,category,split\n" + "".join(f"{n},synth:{s},{sp}\n" for n, (sp, s) in SCENES.items())
    )
    return root
