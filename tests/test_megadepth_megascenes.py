"""``megadepth --megascenes``: positives from a MegaScenes scene's published reconstructions, on
the test bucket (real pictures; model 0 pycolmap's own mapping of them, which joins the two
"sides" into one surface; model 1 written from known tracks), over HTTP and from a folder."""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from doppel_data.bucket.layout import photo
from doppel_data.labels.directions import pair_label
from doppel_data.scene import markers
from tests import bucket
from tests.bucket import BucketServer, Rule
from tests.helpers import cli, refused

pytestmark = pytest.mark.slow
MODELS = f"reconstruct/{bucket.folder(bucket.SCENE_ID)}/colmap"


def _run(root: object, out: Path, *extra: object, ref: object = bucket.SCENE_ID):
    cache = out.parent / "cache"
    args = ("megadepth", "--megascenes", ref, "--root", root, "--out", out, "--cache", cache)
    return cli(*args, "--max-num-features", "2048", *extra)


def file_overlaps(models: list[Path]) -> dict[tuple[str, str], float]:
    """Brute force on what pycolmap reads: each registered image's points as a set, every
    pair's min(|A∩B|/|A|, |A∩B|/|B|), then by file (copies of one file: no pair; a file
    pair seen twice: its largest overlap)."""
    import pycolmap

    out: dict[tuple[str, str], float] = {}
    for model in models:
        rec = pycolmap.Reconstruction(model)
        seen: dict[int, set[int]] = {i: set() for i in rec.images}
        for pid, point in rec.points3D.items():
            for el in point.track.elements:
                seen[el.image_id].add(pid)
        for i, j in itertools.combinations(sorted(seen), 2):
            fa, fb = sorted((photo(rec.images[i].name)[1], photo(rec.images[j].name)[1]))
            shared = len(seen[i] & seen[j])
            if fa != fb and shared:
                value = min(shared / len(seen[i]), shared / len(seen[j]))
                out[fa, fb] = max(out.get((fa, fb), 0.0), value)
    return out


def _file(title: str) -> str:
    return title.removeprefix("File:").replace(" ", "_")


def _side(p: bucket.Photo) -> str | None:
    """The side the bucket files a photo under (the portal is under north)."""
    sides = {"north" if s in (bucket.NORTH, bucket.PORTAL) else "south" for s in p.subcats}
    if set(p.subcats) - {bucket.NORTH, bucket.PORTAL, bucket.SOUTH}:
        return None
    return sides.pop() if len(sides) == 1 else None


def test_positives_from_published_models(
    server: BucketServer, megascenes_bucket: Path, tmp_path: Path
) -> None:
    out = tmp_path / "md"
    proc = _run(server.url, out, "--overlap", "0.1", "0.7")
    assert proc.returncode == 0, proc.stderr[-3000:]
    scene = out / "megascenes_7"
    assert proc.stdout.strip().endswith(str(scene))
    pairs = pd.read_parquet(scene / "pairs.parquet")
    images = pd.read_parquet(scene / "images.parquet").set_index("image_id")
    pos, neg = pairs[pairs["label"] == 1], pairs[pairs["label"] == 0]
    assert len(pos) == len(neg) > 0 and (pairs["source"] == "megadepth").all()
    assert neg["flipped"].isin(["a", "b"]).all()
    # every positive's overlap is the brute force's on the published files
    truth = file_overlaps(sorted((megascenes_bucket / MODELS).iterdir()))
    files = images["title"].map(_file)
    for a, b, value in zip(pos["image_a"], pos["image_b"], pos["overlap"], strict=True):
        key = tuple(sorted((files[a], files[b])))
        assert value == pytest.approx(truth[key], abs=1e-12)
        assert 0.1 <= value <= 0.7
    # model 1's three photos of no side: each pair in range (its largest overlap over both
    # models) is a positive
    ends = zip(pos["image_a"], pos["image_b"], strict=True)
    got = {tuple(sorted((files[a], files[b]))) for a, b in ends}
    assert {k for k in bucket.SMALL_OVERLAPS if 0.1 <= truth[k] <= 0.7} <= got
    # in range and not across sides, every file pair is there (fewer than --max-pairs)
    side = {p.key: _side(p) for p in bucket.photos()}
    lab = pd.read_parquet(scene / "images.parquet")
    wanted = {k for k, v in truth.items() if 0.1 <= v <= 0.7}
    crossing = {k for k in wanted if pair_label(side.get(k[0]), side.get(k[1])) == 0}
    assert crossing, "model 0 joins north and south: some of its pairs cross"
    assert got == wanted - crossing
    # no positive joins opposite sides; the model that joined them is named collapsed
    assert not any(pair_label(side[a], side[b]) == 0 for a, b in got)
    mark = markers.read(scene, "megadepth")
    summary = mark["summary"]
    by_model = {m["model"]: m for m in summary["models"]}
    assert by_model["0"]["collapsed"] and by_model["0"]["cross_side"] == len(crossing)
    assert not by_model["1"]["collapsed"] and by_model["1"]["cross_side"] == 0
    assert by_model["1"]["registered"] == 3 and by_model["1"]["candidates"] >= 1
    assert summary["collapsed_models"] == ["0"] and summary["scene_id"] == bucket.SCENE_ID
    assert "collapsed" in proc.stderr
    # each photo credited from the index and raw_metadata.json, as an imported one
    for p in bucket.photos():
        rows = lab[lab["title"].map(_file) == p.key]
        if p.key not in {f for k in got for f in k}:
            assert rows.empty
            continue
        row = rows.iloc[0]
        assert (row["license"], row["status"]) == (p.license, "ok")
        if p.file != "Detail.jpg":  # its raw_metadata.json does not parse
            assert row["image_id"] == f"commons:{p.page_id}"
            assert row["artist"] == f"Author {p.page_id}"
    # only the model files, the scene's metadata and the pictures its pairs use were asked
    sent = server.fetched()
    assert not [p for p in sent if p.startswith("databases/")]
    pictures = {p for p in sent if "/pictures/" in p}
    assert len(pictures) == len(lab) == len(got_files := {f for k in got for f in k})
    assert {p.rsplit("/", 1)[-1] for p in pictures} == got_files
    # run twice: the second asks nothing under images/ or reconstruct/
    before = len(server.log)
    proc = _run(server.url, out, "--overlap", "0.1", "0.7")
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = [p for p, *_ in server.log[before:]]
    assert not [p for p in again if p.startswith(("images/", "reconstruct/"))], again
    assert pd.read_parquet(scene / "pairs.parquet").equals(pairs)


def test_split_takes_them_with_their_licenses(
    megascenes_bucket: Path, synth_dataset: Path, tmp_path: Path
) -> None:
    """Several scenes in one folder, each marked; split --megadepth takes them into
    train_megadepth, its license rule applied to each photo's license and author."""
    root = tmp_path / "ds"
    shutil.copytree(synth_dataset, root, symlinks=True)
    md = root / "md"
    for ref in (bucket.SCENE_ID, bucket.NO_SIDES):
        proc = _run(megascenes_bucket, md, ref=ref)
        assert proc.returncode == 0, proc.stderr[-3000:]
    assert markers.read(md / "megascenes_7", "megadepth")  # the first is still done
    tower = md / "plain_tower"
    assert pq.read_table(tower / "pairs.parquet").num_rows == 0  # a model with no image
    assert "no pair" in proc.stderr and markers.read(tower, "megadepth")
    split = ("split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--megadepth", "md")
    proc = cli(*split, "--out", "m", cwd=root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = pd.read_parquet(root / "m" / "train_megadepth.parquet")
    assert set(got["scene"]) == {"megascenes_7"} and set(got["source"]) == {"megadepth"}
    assert cli("validate", "m", cwd=root).returncode == 0
    # Detail.jpg is "All rights reserved" in the index: its pairs were made, split drops them
    images = pd.read_parquet(md / "megascenes_7" / "images.parquet")
    detail = images.loc[images["title"] == "File:Detail.jpg", "image_id"].iloc[0]
    made = pd.read_parquet(md / "megascenes_7" / "pairs.parquet")
    assert detail in set(made["image_a"]) | set(made["image_b"])
    kept = set(got["image_a"]) | set(got["image_b"])
    assert not {detail, f"{detail}:flip"} & kept
    credited = images[images["image_id"].isin({k.removesuffix(":flip") for k in kept})]
    assert (credited["license"] == "CC BY-SA 4.0").all() and credited["artist"].notna().all()
    # an ids release names them as MegaScenes' copies, by their bucket key (hydrate's way)
    assert cli("export", "m", "--format", "ids", "--out", "ids", cwd=root).returncode == 0
    release = pd.read_parquet(root / "ids" / "images.parquet")
    ours = release[release["image_id"].isin(set(credited["image_id"]))]
    assert len(ours) == len(credited) and (ours["source"] == "megascenes").all()
    assert ours["url"].str.contains("/0/pictures/").all()
    # a test landmark's reconstruction cannot feed train_megadepth: by its MegaScenes id, or
    # by its category, whatever the folders are called
    lm = root / "landmarks.csv"
    header, *rest = lm.read_text().splitlines()
    for row in (
        f"elsewhere,Other,test,megascenes,{bucket.SCENE_ID}",
        f"basilica,{bucket.CATEGORY.replace('_', ' ')},test,,",
    ):
        lines = [f"{header},source,megascenes_id", *(r + ",," for r in rest), row]
        lm.write_text("\n".join(lines) + "\n")
        refused(cli(*split, "--out", "m3", cwd=root), 2, "megascenes_7", "test landmark")


BAD = {
    "unknown id": (lambda root: None, 99, 2, "99"),
    "no published model": (lambda root: shutil.rmtree(root / MODELS), 7, 2, "no published"),
    "model cut short": (
        lambda root: _cut(root / MODELS / "0" / "points3D.bin"),
        7,
        2,
        "points3D.bin",
    ),
    "not a model": (
        lambda root: (root / MODELS / "1" / "images.bin").write_bytes(b"<html>nope</html>"),
        7,
        2,
        "images.bin",
    ),
}


def _cut(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 100])


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_line(case: str, copy: Path, tmp_path: Path) -> None:
    spoil, ref, code, word = BAD[case]
    spoil(copy)
    out = tmp_path / "md"
    refused(_run(copy, out, "--scene", "s", ref=ref), code, word)
    assert not (out / "s" / ".doppel" / "megadepth.json").exists()


def test_a_failing_server_is_exit_3(server: BucketServer, tmp_path: Path) -> None:
    server.rules = [Rule("reconstruct/", "503", times=100)]
    refused(_run(server.url, tmp_path / "md", "--retries", "1"), 3, "still failing")


def test_a_build_runs_megadepth_rows(server: BucketServer, tmp_path: Path) -> None:
    """A list row with source megascenes and split megadepth: its pairs in train_megadepth."""
    lm = tmp_path / "lm.csv"
    lm.write_text(
        "scene,category,split,source,megascenes_id\n"
        f"basilica,{bucket.CATEGORY},megadepth,megascenes,{bucket.SCENE_ID}\n"
        "sa,synth:3,train,,\n"
        "sc,synth:4,test,,\n"
    )
    (tmp_path / "b.toml").write_text(
        f'[megadepth]\nroot = "{server.url}"\ncache = "{tmp_path / "cache"}"\nmax_pairs = 6\n\n'
        "[synth]\nviews = 4\ndifficulty = 0.0\nwidth = 320\n\n"
        "[colmap]\nmax_num_features = 1024\n\n[flip]\nmax_pairs = 4\n"
    )
    out = tmp_path / "out"
    args = ("build", lm, "--config", tmp_path / "b.toml", "--out", out)
    proc = cli(*args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "build.json").read_text())
    assert [r["stage"] for r in summary["scenes"]["basilica"]] == ["megadepth"]
    got = pd.read_parquet(out / "manifest" / "train_megadepth.parquet")
    made = pd.read_parquet(out / "megadepth" / "basilica" / "pairs.parquet")
    assert len(made) == 12  # 6 positives (max_pairs), 6 mirrors
    assert set(got["scene"]) == {"basilica"} and 0 < len(got) <= 12
    before = len(server.log)
    assert cli(*args).returncode == 0
    assert len(server.log) == before  # up to date: nothing asked
