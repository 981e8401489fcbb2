"""``export --format ids`` then ``hydrate``: a release rebuilt from a real MediaWiki, on a
wiki of its own (the tests re-upload and delete files in it)."""

from __future__ import annotations

import json
import shutil
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from doppel_data.images.hashes import dhash
from doppel_data.publish.manifest import SETS
from doppel_data.scene import checksums
from tests.helpers import cli, refused, rewrite_parquet, start
from tests.mediawiki import fixture
from tests.mediawiki.wiki import LocalWiki, available

pytestmark = [pytest.mark.slow, pytest.mark.mediawiki]
HALL = "Hydra Hall"
SIDES = {"North": f"North facade of {HALL}", "South": f"South facade of {HALL}"}
REUPLOADED, DELETED = "North 1.jpg", "South 2.jpg"


def _photos(folder: Path, first: int, names: list[str]) -> Path:
    folder.mkdir(parents=True)
    for k, name in enumerate(names):
        side = SIDES[name.split()[0]]
        (folder / name).write_bytes(fixture._image(first + k))
        (folder / f"{name}.txt").write_text(fixture.description([side], k))
    return folder


@pytest.fixture(scope="module")
def hall(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalWiki]:
    if not available():
        pytest.skip("MediaWiki and PHP are not installed (see README: test set-up)")
    root = tmp_path_factory.mktemp("hydra")
    wiki = LocalWiki(root)
    wiki.install()
    for title, text in fixture.TEMPLATES.items():
        wiki.edit(title, text)
    wiki.edit(f"Category:{HALL}", "A test landmark.")
    for side in SIDES.values():
        wiki.edit(f"Category:{side}", f"[[Category:{HALL}]]")
    names = [f"{s} {k}.jpg" for s in ("North", "South") for k in range(4)]
    wiki.import_images(_photos(root / "upload", 900, names))
    wiki.run_jobs()
    wiki.start()
    yield wiki
    wiki.stop()


def _pairs(images: pd.DataFrame) -> pd.DataFrame:
    """Every pair of the crawled photos, labelled by side and verified (no matching)."""
    ok = images[images["status"] == "ok"].sort_values("image_id")
    rows = []
    for i, a in enumerate(ok.itertuples()):
        for b in list(ok.itertuples())[i + 1 :]:
            same = a.direction == b.direction
            rows.append(
                {
                    "scene": a.scene,
                    "image_a": a.image_id,
                    "image_b": b.image_id,
                    "n_kp_a": 500,
                    "n_kp_b": 500,
                    "n_raw_matches": 80,
                    "n_inliers": 40,
                    "config": "UNCALIBRATED",
                    "verified": True,
                    "direction_a": a.direction,
                    "direction_b": b.direction,
                    "label": 1 if same else 0,
                }
            )
    return pd.DataFrame(rows).astype({"label": "int8"})


@pytest.fixture(scope="module")
def release(hall: LocalWiki, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """crawl, adopt (pairs made here), split and export --format ids; then the wiki changes:
    one photo is re-uploaded."""
    root = tmp_path_factory.mktemp("release")
    api = ("--api-url", hall.api_url)
    proc = cli("crawl", HALL, *api, "--width", "250", "--scene", "hall", "--out", root / "scenes")
    assert proc.returncode == 0, proc.stderr
    scene = root / "scenes" / "hall"
    _pairs(pd.read_parquet(scene / "images.parquet")).to_parquet(scene / "pairs.parquet")
    assert cli("adopt", scene).returncode == 0
    (root / "lm.csv").write_text(f"scene,category,split\nhall,Category:{HALL},test\n")
    steps = [
        ("split", "--scenes", "scenes", "--landmarks", "lm.csv", "--out", "manifest"),
        ("export", "manifest", "--format", "ids", "--out", "release"),
        ("validate", "--export", "release"),
    ]
    for args in steps:
        proc = cli(*args, cwd=root)
        assert proc.returncode == 0, (args, proc.stderr[-2000:])
    again = root / "again"
    _photos(again, 990, [REUPLOADED])
    hall.php("importImages.php", "--comment-ext=txt", "--user=Admin", "--overwrite", str(again))
    return root / "release"


def _hydrate(wiki: LocalWiki, release: Path, out: Path, *extra: object):
    return cli("hydrate", release, "--api-url", wiki.api_url, "--out", out, *extra)


def _manifest(folder: Path, s: str) -> pd.DataFrame:
    cols = ["pair_id", "image_a", "image_b", "path_a", "path_b", "label", "set", "source"]
    return pd.read_parquet(folder / f"{s}.parquet")[cols].reset_index(drop=True)


def test_hydrate_rebuilds_the_release(hall: LocalWiki, release: Path, tmp_path: Path) -> None:
    hall.clear_log()
    out = tmp_path / "hydrated"
    proc = _hydrate(hall, release, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    original = release.parent / "manifest"
    for s in SETS:
        assert _manifest(out, s).equals(_manifest(original, s)), s
    report = json.loads((out / "hydration.json").read_text())
    photos = pd.read_parquet(release / "images.parquet")
    assert report["counts"] == {"fetched": len(photos) - 1, "older": 1, "missing": 0, "refused": 0}
    assert [Path(p).name for p in report["older_versions"]] == [
        Path(photos.loc[photos["title"] == f"File:{REUPLOADED}", "path"].iloc[0]).name
    ]
    for row in photos.itertuples():  # within the threshold of the photo as it was built
        assert (dhash(out / "data" / row.path) ^ int(row.dhash, 16)).bit_count() <= 6
    hydrated = pd.read_parquet(out / "data" / "scenes" / "hall" / "images.parquet")
    assert set(hydrated["sha1"]) == set(photos["sha1"])  # the originals' sha1, the API's
    assert report["api_requests"] <= 25 * len(photos) / 1000 + 2  # one batch, one history
    thumbs = [r["uri"] for r in hall.requests_seen() if "/thumb/" in r["uri"]]
    assert len(thumbs) == len(set(thumbs)) == len(photos)
    for args in (
        ("validate", out),
        ("export", out, "--out", tmp_path / "export"),
        ("report", out, "--out", tmp_path / "report"),
    ):
        proc = cli(*args)
        assert proc.returncode == 0, (args, proc.stderr[-2000:])


def test_a_killed_hydrate_resumes_and_fetches_nothing_twice(
    hall: LocalWiki, release: Path, tmp_path: Path
) -> None:
    out = tmp_path / "hydrated"
    hall.set_rules([{"match": "#/thumb/#", "do": "delay", "ms": 700, "times": 100}])
    hall.clear_log()
    proc = start("hydrate", release, "--api-url", hall.api_url, "--out", out, "--downloads", "1")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list((out / "data").rglob("*.jpg"))) < 2:
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    have = {p.name for p in (out / "data").rglob("*.jpg")}
    assert 2 <= len(have) < 8
    hall.set_rules([])
    hall.clear_log()
    proc = _hydrate(hall, release, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = {Path(r["uri"]).name for r in hall.requests_seen() if "/thumb/" in r["uri"]}
    assert not {n for n in again if any(n.endswith(h) for h in have)}  # nothing twice
    assert len(list((out / "data").rglob("*.jpg"))) == 8


def test_a_deleted_photo_is_missing_and_its_pairs_can_be_dropped(
    hall: LocalWiki, release: Path, tmp_path: Path
) -> None:
    listing = tmp_path / "delete.txt"
    listing.write_text(f"File:{DELETED}\n")
    hall.php(
        "deleteBatch.php", "-u", "Admin", "-r", "test: deleted after the release", str(listing)
    )
    out = tmp_path / "hydrated"
    proc = _hydrate(hall, release, out)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "1 photos missing" in proc.stderr and "Traceback" not in proc.stderr
    report = json.loads((out / "hydration.json").read_text())
    [problem] = report["problems"]
    assert problem["title"] == f"File:{DELETED}" and problem["status"] == "missing"
    proc = _hydrate(hall, release, out, "--drop-missing")
    assert proc.returncode == 0, proc.stderr[-3000:]
    original = release.parent / "manifest"
    path = problem["path"]
    for s in SETS:
        want = _manifest(original, s)
        want = want[(want["path_a"] != path) & (want["path_b"] != path)].reset_index(drop=True)
        assert _manifest(out, s).equals(want), s
    card = json.loads((out / "card.json").read_text())
    assert card["hydration"]["dropped"]["photos"] == [path]
    assert card["hydration"]["dropped"]["pairs"]["test"] == len(problem["pairs"]["test"]) > 0


def test_local_photos_and_mirrors_hydrate_from_your_copies(
    split_dataset: Path, tmp_path: Path
) -> None:
    """Synth photos (a local source) found by sha1 under --local; mirrors made again."""
    release = tmp_path / "release"
    proc = cli("export", split_dataset / "manifest", "--format", "ids", "--out", release)
    assert proc.returncode == 0, proc.stderr
    photos = pd.read_parquet(release / "images.parquet")
    assert (photos["source"] == "mirror").sum() > 0
    out = tmp_path / "hydrated"
    proc = cli("hydrate", release, "--out", out)  # no Commons photo: no wiki asked
    assert proc.returncode == 1 and "missing" in proc.stderr  # where are your copies?
    proc = cli("hydrate", release, "--out", out, "--local", split_dataset / "scenes")
    assert proc.returncode == 0, proc.stderr[-3000:]
    for s in SETS:
        assert _manifest(out, s).equals(_manifest(split_dataset / "manifest", s)), s
    for row in photos.itertuples():
        assert (dhash(out / "data" / row.path) ^ int(row.dhash, 16)).bit_count() <= 6
    assert cli("validate", out).returncode == 0


def _spoil(release: Path, how: str, target: Path) -> None:
    """A release made elsewhere, spoiled: a photo path that leaves --out (with sums made to
    match, as whoever spoiled it would), or a file changed after its sums were written."""
    if how == "sums":
        (release / "card.json").write_text((release / "card.json").read_text() + " ")
        return
    evil = str(target) if how == "absolute" else "scenes/hall/../../../../../x.jpg"
    first = pd.read_parquet(release / "images.parquet")["path"].iloc[0]

    def swap(df: pd.DataFrame) -> pd.DataFrame:
        return df.replace({first: evil})

    rewrite_parquet(release / "images.parquet", swap)
    for s in SETS:
        rewrite_parquet(release / "manifest" / f"{s}.parquet", swap)
    checksums.write(release, list(checksums.read(release)))


@pytest.mark.parametrize("how", ["absolute", "dotdot", "sums"])
def test_an_untrusted_release_is_refused_before_anything_is_written(
    hall: LocalWiki, release: Path, tmp_path: Path, how: str
) -> None:
    copy = tmp_path / "release"
    shutil.copytree(release, copy, symlinks=True)
    evil = tmp_path / "x.jpg"
    _spoil(copy, how, evil)
    out = tmp_path / "work" / "hydrated"
    hall.clear_log()
    words = {"absolute": "relative", "dotdot": "relative", "sums": "card.json"}[how]
    refused(_hydrate(hall, copy, out), 2, words)
    assert not out.exists() and not evil.exists() and not (tmp_path / "x.jpg").exists()
    assert hall.requests_seen() == []  # not one request either


@pytest.mark.parametrize(
    ("api", "words"),
    [
        ("http://127.0.0.1:9/w/api.php", ["nothing answers at http://127.0.0.1:9/"]),
        ("http://doppel-data-test.invalid/w/api.php", ["doppel-data-test.invalid", "resolve"]),
    ],
)
def test_an_unreachable_wiki_is_exit_3(
    hall: LocalWiki, release: Path, tmp_path: Path, api: str, words: list[str]
) -> None:
    """As for the crawl and the bucket: the network's failure, with the host named, in one
    line within seconds at a user's waits (no backoff for a wiki that never answered), and
    no output folder made."""
    t = time.monotonic()
    proc = cli(
        "hydrate", release, "--api-url", api, "--out", tmp_path / "h",
        env={"DOPPEL_DATA_SLEEP_SCALE": "1"}, timeout=120,
    )  # fmt: skip
    assert time.monotonic() - t < 10
    refused(proc, 3, *words)
    assert len([ln for ln in proc.stderr.splitlines() if ln.strip()]) == 1, proc.stderr
    assert not (tmp_path / "h").exists()
