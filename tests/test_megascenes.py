"""``megascenes``: a MegaScenes-shaped bucket of real photos and a real pycolmap database
(descriptors dropped, as published), served over HTTP on 127.0.0.1 and read from a folder."""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from doppel_data.bucket.layout import photo
from doppel_data.labels.landmarks import read_landmarks
from doppel_data.scene import markers
from tests import bucket
from tests.bucket import BucketServer, Rule
from tests.helpers import cli, describe_their_files, refused, rewrite_parquet

pytestmark = pytest.mark.slow
DB = f"databases/main/{bucket.folder(bucket.SCENE_ID)}/database.db"
LABELLED = {f"North_{k}.jpg" for k in range(4)} | {bucket.PORTAL_KEY}
LABELLED |= {f"South_{k}.jpg" for k in range(4)}


def _import(root: str | Path, out: Path, *extra: object, ref: object = bucket.SCENE_ID):
    return cli(
        "megascenes", ref, "--root", root, "--out", out, "--cache", out.parent / "cache", *extra
    )


def _database_pairs(db: Path) -> dict[tuple[str, str], tuple[int, int]]:
    """(file, file) -> (raw matches, inliers) of the database's pairs with matches, straight
    from SQLite; of a file stored twice (two subcategories), the copies' pair with most
    inliers (then raw matches), and no pair of a file with its own copy."""
    con = sqlite3.connect(db)
    names = dict(con.execute("SELECT image_id, name FROM images"))
    inliers = dict(con.execute("SELECT pair_id, rows FROM two_view_geometries"))
    out = {}
    for pid, rows in con.execute("SELECT pair_id, rows FROM matches WHERE rows > 0"):
        a, b = names.get(pid // 2147483647), names.get(pid % 2147483647)
        if a is None or b is None:
            continue  # an image deleted from the names (rename_database)
        key = tuple(sorted((photo(a)[1], photo(b)[1])))
        found = (rows, inliers.get(pid, 0))
        if key[0] != key[1] and (found[1], found[0]) > (
            out.get(key, (-1, -1))[1],
            out.get(key, (-1, -1))[0],
        ):
            out[key] = found
    con.close()
    return out


def _pairs_by_file(scene: Path) -> dict[tuple[str, str], tuple[int, int]]:
    images = pd.read_parquet(scene / "images.parquet").set_index("image_id")
    file = images["title"].str.removeprefix("File:").str.replace(" ", "_")
    pairs = pd.read_parquet(scene / "pairs.parquet")
    return {
        tuple(sorted((file[a], file[b]))): (n, i)
        for a, b, n, i in pairs[["image_a", "image_b", "n_raw_matches", "n_inliers"]].itertuples(
            index=False
        )
    }


def test_import_over_http(server: BucketServer, megascenes_bucket: Path, tmp_path: Path) -> None:
    out = tmp_path / "scenes"
    proc = _import(server.url, out, "--scene", "basilica")
    assert proc.returncode == 0, proc.stderr
    scene = out / "basilica"
    images = pd.read_parquet(scene / "images.parquet")
    by_file = images.assign(file=images["title"].str[5:].str.replace(" ", "_")).set_index("file")
    # labels by subcategory: own names, inherited from the north facade, none for a photo
    # in both sides, none for art (excluded) and for a subcategory without a direction
    assert set(by_file.index[by_file["direction"] == "north"]) == {
        *(f"North_{k}.jpg" for k in range(4)),
        bucket.PORTAL_KEY,
    }
    south = {f"South_{k}.jpg" for k in range(4)}
    assert set(by_file.index[by_file["direction"] == "south"]) == south
    assert by_file.loc[bucket.PORTAL_KEY, "direction_rule"].startswith(
        f"Category:{bucket.PORTAL.replace('_', ' ')}: inherited"
    )
    assert "conflicting labels" in by_file.loc["Both_sides.jpg", "direction_rule"]
    assert pd.isna(by_file.loc["Painting.jpg", "direction"])
    cats = pd.read_parquet(scene / "categories.parquet").set_index("title")
    art = cats.loc["Category:" + bucket.ART.replace("_", " ")]
    assert art["rule"].startswith("excluded: not photos") and pd.isna(art["label"])
    assert pd.isna(by_file.loc["Detail.jpg", "direction"])
    # licenses from the index, authors from raw_metadata.json without markup
    north = by_file.loc["North_0.jpg"]
    assert north["license"] == "CC BY-SA 4.0"
    assert north["license_url"] == bucket.LICENSES["CC BY-SA 4.0"]
    assert north["artist"] == "Author 100" and north["image_id"] == "commons:100"
    assert north["description_url"].endswith("File:North_0.jpg")
    local = (scene / north["local_path"]).read_bytes()
    assert north["sha1"] == hashlib.sha1(local).hexdigest() and north["size_bytes"] == len(local)
    # only the labelled pictures were fetched, and never the descriptors
    pictures = {Path(p).name for p in server.fetched() if "/pictures/" in p}
    assert pictures == LABELLED
    assert describe_their_files(scene / "images.parquet") == len(LABELLED)
    assert not [p for p, *_ in server.log if "descriptors" in p]
    # pairs: exactly the database's, between kept photos, labelled, verified at 15
    db = _database_pairs(megascenes_bucket / DB)
    mine = _pairs_by_file(scene)
    kept = {k: v for k, v in db.items() if set(k) <= LABELLED}
    assert mine == kept and len(mine) > 20
    pairs = pd.read_parquet(scene / "pairs.parquet")
    assert (pairs["verified"] == (pairs["n_inliers"] >= 15)).all()
    assert set(pairs["label"].dropna()) == {0, 1}
    assert (scene / "suspicious.parquet").is_file() and markers.read(scene, "megascenes")
    # run twice: the second run fetches nothing, asks nothing
    before = len(server.log)
    again = _import(server.url, out, "--scene", "basilica")
    assert again.returncode == 0, again.stderr
    assert len(server.log) == before
    assert pd.read_parquet(scene / "pairs.parquet").equals(pairs)


@pytest.mark.parametrize("style", ["commons", "subcat", "bare"])
def test_a_local_mirror_with_any_documented_prefix(copy: Path, tmp_path: Path, style: str) -> None:
    """Database names with or without ``commons/<subcat>/``: the same pairs."""
    bucket.rename_database(copy / DB, style)
    out = tmp_path / "scenes"
    proc = _import(copy, out)
    assert proc.returncode == 0, proc.stderr
    scene = out / f"megascenes_{bucket.SCENE_ID}"
    want = {k: v for k, v in _database_pairs(copy / DB).items() if set(k) <= LABELLED}
    assert _pairs_by_file(scene) == want and want
    assert len(list((scene / "images").iterdir())) == len(LABELLED)


def test_downloads_resume_and_wait_out_a_busy_server(server: BucketServer, tmp_path: Path) -> None:
    server.rules = [Rule("North_1.jpg", "cut"), Rule("database.db", "503", times=2)]
    out = tmp_path / "scenes"
    proc = _import(server.url, out, "--scene", "b")
    assert proc.returncode == 0, proc.stderr
    north = [s for p, s, _ in server.log if p.endswith("North_1.jpg")]
    assert north == [200, 206]  # cut short, then resumed where it stopped
    assert [s for p, s, _ in server.log if p.endswith("database.db")] == [503, 503, 200]
    images = pd.read_parquet(out / "b" / "images.parquet").set_index("title")
    row = images.loc["File:North 1.jpg"]
    source = server.root / "images/000/007/commons" / bucket.NORTH / "0/pictures/North_1.jpg"
    assert row["sha1"] == hashlib.sha1(source.read_bytes()).hexdigest()


def _drop_column(path: Path) -> None:
    rewrite_parquet(path, lambda df: df.drop(columns="license_url"))


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


BAD = {
    "unknown id": (lambda root: None, 99, 2, "99"),
    "unknown name": (lambda root: None, "No_such_place", 2, "No_such_place"),
    "no direction subcategory": (lambda root: None, bucket.NO_SIDES, 2, "direction"),
    "index columns": (
        lambda root: _drop_column(root / "metadata/images_index.parquet"),
        7,
        2,
        "license_url",
    ),
    "database not sqlite": (lambda root: (root / DB).write_bytes(b"<html>oops"), 7, 2, "SQLite"),
    "database cut short": (lambda root: _truncate(root / DB), 7, 2, "cut short"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_line(case: str, copy: Path, tmp_path: Path) -> None:
    spoil, ref, code, word = BAD[case]
    spoil(copy)
    out = tmp_path / "scenes"
    proc = _import(copy, out, "--scene", "s", ref=ref)
    refused(proc, code, word)
    assert not (out / "s" / ".doppel" / "megascenes.json").exists()


def test_unreachable_root_and_a_failing_server(server: BucketServer, tmp_path: Path) -> None:
    out = tmp_path / "scenes"
    refused(
        _import("http://127.0.0.1:9/", out, "--retries", "1"), 3, "nothing answers", "127.0.0.1:9"
    )
    server.rules = [Rule("categories.json", "503", times=100)]
    refused(_import(server.url, out, "--retries", "2"), 3, "still failing")
    refused(_import(tmp_path / "nowhere", out), 2, "no such folder")


def test_an_imported_scene_goes_through_the_pipeline(
    server: BucketServer, synth_dataset: Path, tmp_path: Path
) -> None:
    """filter, flip, split, validate, export and report take it like a mined scene."""
    root = tmp_path / "ds"
    shutil.copytree(synth_dataset, root, symlinks=True)
    proc = _import(server.url, root / "scenes", "--scene", "basilica")
    assert proc.returncode == 0, proc.stderr
    scene = root / "scenes" / "basilica"
    for args in (
        ("filter", scene),
        ("flip", scene, "--max-pairs", "6", "--max-num-features", "2048"),
    ):
        proc = cli(*args)
        assert proc.returncode == 0, proc.stderr
    lm = root / "landmarks.csv"
    lm.write_text(lm.read_text() + "basilica,Test_Basilica,train\n")
    steps = [
        ("split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "manifest"),
        ("validate", "manifest"),
        ("export", "manifest", "--out", "export"),
        ("validate", "--export", "export"),
        ("report", "manifest", "--out", "report"),
        ("matches", "manifest", "--matcher", "colmap", "--cache", "cache"),
        ("export", "manifest", "--format", "ids", "--out", "ids"),
    ]
    for args in steps:
        proc = cli(*args, cwd=root)
        assert proc.returncode == 0, (args, proc.stderr[-2000:])
    train = pq.read_table(root / "manifest" / "train.parquet").to_pandas()
    flip = pq.read_table(root / "manifest" / "train_flip.parquet").to_pandas()
    assert (train["scene"] == "basilica").sum() > 0
    assert ((flip["scene"] == "basilica") & (flip["source"] == "flip")).sum() > 0
    assert (root / "report" / "index.html").is_file()
    # an ids release names the imported photos by their bucket address: hydrate fetches them
    photos = pd.read_parquet(root / "ids" / "images.parquet")
    imported = photos[photos["source"] == "megascenes"]
    assert len(imported) > 0 and imported["url"].str.startswith(server.url).all()
    before = len(server.log)
    proc = cli("hydrate", "ids", "--out", "hydrated", "--local", "scenes", cwd=root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len([p for p, *_ in server.log[before:] if "/pictures/" in p]) == len(imported)
    assert pq.read_table(root / "hydrated" / "train.parquet").num_rows == len(train)
    # the colmap matcher reads natural pairs from the published database, flips from flip's
    index = pd.read_parquet(root / "manifest" / "matches_colmap.parquet")
    for set_name, rows in (("train", train), ("train_flip", flip)):
        ours = rows.reset_index(drop=True)
        for k in ours.index[ours["scene"] == "basilica"][:6]:
            file = index.loc[(index["set"] == set_name) & (index["row"] == k), "file"].iloc[0]
            got = np.load(root / file, allow_pickle=True).item()  # relative to where it ran
            assert len(got["conf"]) == ours.loc[k, "n_raw_matches"]
            assert int((got["conf"] > 0.8).sum()) == ours.loc[k, "n_inliers"]


@pytest.mark.parametrize("over", ["http", "folder"])
def test_discover_ranks_scenes_from_the_index_alone(
    over: str, server: BucketServer, megascenes_bucket: Path, tmp_path: Path
) -> None:
    root = server.url if over == "http" else megascenes_bucket
    out = tmp_path / "candidates.csv"
    proc = cli("discover", "--megascenes", "--root", root, "--cache", tmp_path, "--out", out)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 1  # the tower's one subcategory has no direction
    row = rows[0]
    # north and south facades (the photo in both counts in each); the portal has no word of
    # its own, the art and the collection are not sides
    assert row["files_per_direction"] == "north:5;south:5"
    assert row["labelled_subcategories"] == "2" and row["has_opposite"] == "True"
    assert (row["source"], row["megascenes_id"], row["category"]) == (
        "megascenes",
        str(bucket.SCENE_ID),
        bucket.CATEGORY,
    )
    # 13 files in 15 index rows: the photo in both sides and North 2 are stored twice
    assert row["opposite_files"] == "5" and row["images"] == "13"
    assert float(row["license_ok_share"]) == pytest.approx(12 / 13, abs=1e-3)
    if over == "http":
        assert {p.split("/")[0] for p in server.fetched()} == {"metadata"}
    # once each row has a split, the CSV is a landmark list
    out.write_text(out.read_text().replace(",,megascenes,", ",train,megascenes,"))
    assert read_landmarks(out)[0]["source"] == "megascenes"


def test_a_build_imports_megascenes_rows(server: BucketServer, tmp_path: Path) -> None:
    """A list row with source megascenes is a source unit, and no mine-pairs."""
    lm = tmp_path / "lm.csv"
    lm.write_text(
        "scene,category,split,source,megascenes_id\n"
        f"basilica,{bucket.CATEGORY},train,megascenes,{bucket.SCENE_ID}\n"
        "sc,synth:3,test,,\n"
    )
    (tmp_path / "b.toml").write_text(
        f'[megascenes]\nroot = "{server.url}"\ncache = "{tmp_path / "cache"}"\n\n'
        "[synth]\nviews = 4\ndifficulty = 0.0\nwidth = 320\n\n"
        "[colmap]\nmax_num_features = 1024\n\n[flip]\nmax_pairs = 4\n"
    )
    out = tmp_path / "out"
    args = ("build", lm, "--config", tmp_path / "b.toml", "--out", out)
    proc = cli(*args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "build.json").read_text())
    assert [r["stage"] for r in summary["scenes"]["basilica"]] == ["source", "flip"]
    train = pd.read_parquet(out / "manifest" / "train_flip.parquet")
    assert set(train["scene"]) >= {"basilica"}
    before = len(server.log)
    assert cli(*args).returncode == 0
    assert len(server.log) == before  # up to date: nothing asked


def test_geometry_labels_from_raw_metadata(megascenes_bucket: Path, tmp_path: Path) -> None:
    """With the landmark's position, raw_metadata.json's EXIF position and heading label too:
    a camera 150 m north of it, looking south, sees the north facade."""
    out = tmp_path / "scenes"
    proc = _import(megascenes_bucket, out, "--lat", "48.8867", "--lon", "2.3431", "--scene", "g")
    assert proc.returncode == 0, proc.stderr
    images = pd.read_parquet(out / "g" / "images.parquet").set_index("title")
    north = images.loc["File:North 0.jpg"]
    assert (north["camera_lat"], north["camera_heading"]) == (48.888, 180.0)
    assert (north["geo_direction"], north["label_source"]) == ("north", "both")
    assert images.loc["File:North 1.jpg", "geo_reason"] == "no position"


def test_an_s3_root_caches_and_revalidates(tmp_path: Path) -> None:
    """The S3 root's code on pyarrow's local filesystem: fetched once into the cache, not
    again while size and time hold, again when the file changes; a file resumes."""
    from pyarrow import fs

    from doppel_data.bucket.roots import ArrowRoot, Missing

    base = tmp_path / "bucket"
    (base / "metadata").mkdir(parents=True)
    (base / "metadata" / "categories.json").write_text('{"A": 1}')
    root = ArrowRoot(fs.LocalFileSystem(), str(base), "s3://test/", tmp_path / "cache")
    first = root.cached("metadata/categories.json")
    assert first.read_text() == '{"A": 1}' and root.transferred == 8
    again = ArrowRoot(fs.LocalFileSystem(), str(base), "s3://test/", tmp_path / "cache")
    assert again.cached("metadata/categories.json") == first and again.transferred == 0
    (base / "metadata" / "categories.json").write_text('{"A": 1, "B": 2}')
    third = ArrowRoot(fs.LocalFileSystem(), str(base), "s3://test/", tmp_path / "cache")
    assert third.cached("metadata/categories.json").read_text() == '{"A": 1, "B": 2}'
    dest = tmp_path / "x.json"
    dest.with_name("x.json.partial").write_text('{"A": 1, ')  # a copy killed half-way
    assert third.fetch("metadata/categories.json", dest) == 7  # only the rest
    assert dest.read_text() == '{"A": 1, "B": 2}'
    with pytest.raises(Missing):
        third.fetch("metadata/nothing.json", tmp_path / "y")


@pytest.mark.parametrize("over", ["http", "folder"])
def test_a_scenes_published_models_are_found_and_fetched(
    over: str, server: BucketServer, megascenes_bucket: Path, tmp_path: Path
) -> None:
    """Models where the bucket has them (``colmap/<N>``) and where the README says
    (``sparses/<N>``), found by listing (HTTP: ListObjectsV2) or a folder: each read back by
    pycolmap; a scene without a reconstruction has none; nothing but the listings and the
    model files is asked for."""
    import pycolmap

    from doppel_data.bucket.models import fetch_models
    from doppel_data.bucket.options import BucketConfig
    from doppel_data.bucket.roots import open_bucket

    spec = server.url if over == "http" else str(megascenes_bucket)
    root = open_bucket(BucketConfig(root=spec, cache=tmp_path / "cache", retries=1))
    models = fetch_models(root, bucket.SCENE_ID, tmp_path / "a")
    assert models == [tmp_path / "a" / "0", tmp_path / "a" / "1"]
    assert [pycolmap.Reconstruction(m).num_reg_images() for m in models][1] == 3
    assert pycolmap.Reconstruction(models[0]).num_reg_images() >= 8
    assert len(fetch_models(root, bucket.NO_SIDES_ID, tmp_path / "b")) == 1  # sparses/0
    assert fetch_models(root, 1234, tmp_path / "c") == []
    if over == "http":
        assert {p.split("/")[0] for p in server.fetched()} == {"reconstruct", "?list-type=2"}
        before = len(server.log)
        assert fetch_models(root, bucket.NO_SIDES_ID, tmp_path / "b") == [tmp_path / "b" / "0"]
        assert len(server.log) == before  # what was found is kept: nothing asked again


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.one_of(st.none(), st.sampled_from(["a", "b", "Scène", "c d", "e"])), max_size=60),
    st.integers(1, 7),
    st.booleans(),
    st.integers(1, 9),
)
def test_index_columns_come_back_as_the_names_they_hold(
    values: list[str | None], row_group: int, dictionary: bool, block: int
) -> None:
    """However the index is cut in row groups and stored (plain strings, or a dictionary
    that differs from one row group to the next), each row's code gives back its name, and
    two rows of a scene share a file code when their name keys (spaces as underscores) are
    equal, however the rows are cut in blocks to encode."""
    import tempfile

    import pyarrow as pa

    from doppel_data.stages.discover import megascenes as discover

    files = [None if v is None else v.replace("_", " ") + ".jpg" for v in reversed(values)]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "index.parquet"
        column = pa.array(values, pa.string())
        kind = pa.dictionary(pa.int32(), pa.string()) if dictionary else pa.string()
        schema = pa.schema([("cat", kind), ("image_name", pa.string())])
        with pq.ParquetWriter(path, schema) as writer:
            for start in range(0, max(len(values), 1), row_group):  # each its own dictionary
                part = column.slice(start, row_group)
                part = part.dictionary_encode() if dictionary else part
                names = pa.array(files[start : start + row_group], pa.string())
                writer.write_table(pa.table({"cat": part, "image_name": names}, schema=schema))
        was, discover.FILE_BLOCK = discover.FILE_BLOCK, block
        try:
            columns, file = discover._read_index(path, ["cat"])
        finally:
            discover.FILE_BLOCK = was
    codes, names = columns["cat"]
    assert [None if c < 0 else names[c] for c in codes] == values
    assert len(set(names)) == len(names)  # one code a name
    keys = [None if f is None else f.replace(" ", "_") for f in files]
    for i in range(len(keys)):
        for j in range(len(keys)):
            if values[i] is not None and values[i] == values[j]:  # one scene
                assert (file[i] == file[j]) == (keys[i] == keys[j])
