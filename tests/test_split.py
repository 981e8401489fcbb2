"""split: the paper's sets, caps and balance, leakage refused, licenses, seeded samples."""

from __future__ import annotations

import csv
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

import doppel_data
from doppel_data.errors import UsageError
from doppel_data.images.hash_cache import HashCache
from doppel_data.images.hashes import dhash
from doppel_data.scene.folder import Scene, source_id
from doppel_data.stages.report import paper
from doppel_data.stages.split import photo_hashes
from doppel_data.stages.split import runner as split
from doppel_data.stages.split.phash import close_pairs
from doppel_data.stages.validate import runner as validate
from tests.helpers import (
    cli,
    describe_their_files,
    landmarks,
    made_before_writers_kept_hashes,
    mark_done,
    refused,
    rewrite_parquet,
    run_stage,
    snapshot,
    split_config,
    unchanged_outside,
)


def test_split_follows_the_paper_and_is_byte_identical(synth_dataset: Path, tmp_path: Path) -> None:
    a = run_stage("split", split_config(synth_dataset), tmp_path / "a")
    b = run_stage("split", split_config(synth_dataset), tmp_path / "b")
    for s in split.SETS:
        assert (a / f"{s}.parquet").read_bytes() == (b / f"{s}.parquet").read_bytes(), s
    test = doppel_data.read_manifest(a, "test")
    assert set(test["scene"]) == {"te"} and (test["source"] == "natural").all()
    assert (test["label"] == 1).sum() == (test["label"] == 0).sum() > 0
    train = doppel_data.read_manifest(a, "train")
    assert set(train["scene"]) == {"ta", "tb"} and not (train["source"] == "flip").any()
    flips = doppel_data.read_manifest(a, "train_flip")
    assert (flips.loc[flips["source"] == "flip", "label"] == 0).all()
    assert ((flips["source"] == "natural") & (flips["label"] == 1)).any()  # their positives
    for df in (test, train, flips):
        assert all(Path(p).is_file() for p in df["abs_path_a"])
    suspicious = pd.concat(
        [
            pd.read_parquet(synth_dataset / "scenes" / s / "suspicious.parquet")
            for s in ("ta", "tb", "te")
        ]
    )
    bad = set(suspicious.loc[suspicious["flagged"], "image_id"])
    assert bad and not (set(train["image_a"]) | set(train["image_b"])) & bad
    capped = run_stage("split", split_config(synth_dataset, max_pairs=10), tmp_path / "c")
    assert pd.read_parquet(capped / "train.parquet").groupby("scene").size().max() <= 10
    run_stage("validate", validate.ValidateConfig(manifest_dir=capped))


def test_split_refuses_leakage(
    synth_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the same photo, resized and recompressed, filed in a test and a training scene; hashed
    # in worker processes, as a split of thousands of photos hashes them
    monkeypatch.setattr(photo_hashes, "IN_PROCESS", 1)
    scenes = tmp_path / "scenes"
    shutil.copytree(synth_dataset / "scenes", scenes)
    test_images = pd.read_parquet(scenes / "te" / "images.parquet")
    train_images = pd.read_parquet(scenes / "ta" / "images.parquet")
    pairs = Scene(scenes / "ta").read_pairs()
    victim = pairs.loc[
        pairs["verified"] & ~pairs["suspicious"] & pairs["label"].notna(), "image_a"
    ].iloc[0]
    dst = scenes / "ta" / train_images.set_index("image_id").loc[victim, "local_path"]
    src = scenes / "te" / test_images["local_path"].iloc[0]
    Image.open(src).resize((400, 300)).save(dst, quality=80)
    (scenes / "ta" / "images.parquet").unlink()
    train_images.assign(
        sha1=np.where(train_images["image_id"] == victim, "other", train_images["sha1"])
    ).to_parquet(scenes / "ta" / "images.parquet")
    # as if mined and flipped on these files: the markers name the files they read
    mark_done(Scene(scenes / "ta"), "mine-pairs", "flip")
    config = split.SplitConfig(scenes=scenes, landmarks=synth_dataset / "landmarks.csv")
    with pytest.raises(UsageError, match="look like the same photo"):
        run_stage("split", config, tmp_path / "m")
    lm = tmp_path / "lm.csv"
    lm.write_text(
        (synth_dataset / "landmarks.csv").read_text().replace("tb,synth:2,train", "tb,synth:2,test")
    )
    proc = cli(
        "split",
        "--scenes",
        str(synth_dataset / "scenes"),
        "--landmarks",
        str(lm),
        "--out",
        str(tmp_path / "n"),
        "--phash-threshold",
        "0",
    )
    assert proc.returncode == 0, proc.stderr  # tb is now a test scene: no training use of it
    lm.write_text("scene,category,split\nta,x,train\n")
    proc = cli(
        "split",
        "--scenes",
        str(synth_dataset / "scenes"),
        "--landmarks",
        str(lm),
        "--out",
        str(tmp_path / "o"),
    )
    assert proc.returncode == 2 and "not in" in proc.stderr and "Traceback" not in proc.stderr


def test_licenses_decide_which_images_may_enter_a_set(synth_dataset: Path, tmp_path: Path) -> None:
    scenes = tmp_path / "scenes"
    shutil.copytree(synth_dataset / "scenes", scenes)
    pairs = Scene(scenes / "ta").read_pairs()
    used = pairs.loc[pairs["verified"] & ~pairs["suspicious"] & pairs["label"].notna()]
    ids = list(dict.fromkeys([*used["image_a"], *used["image_b"]]))
    nc, none, anonymous, pd_anonymous = ids[:4]
    images = pd.read_parquet(scenes / "ta" / "images.parquet")
    plant = {
        nc: ("CC BY-NC 2.0", "Someone"),
        none: (None, "Someone"),
        anonymous: ("CC BY-SA 4.0", None),
        pd_anonymous: ("Public domain", None),
    }
    for image_id, (lic, who) in plant.items():
        images.loc[images["image_id"] == image_id, ["license", "artist"]] = (lic, who)
    images.to_parquet(scenes / "ta" / "images.parquet")
    mark_done(Scene(scenes / "ta"), "mine-pairs", "flip")
    config = split.SplitConfig(scenes=scenes, landmarks=synth_dataset / "landmarks.csv")
    m = run_stage("split", config, tmp_path / "m")
    rows = pd.concat(pd.read_parquet(m / f"{s}.parquet") for s in split.SETS)
    everywhere = set(rows["image_a"].map(source_id)) | set(rows["image_b"].map(source_id))
    card = json.loads((m / "card.json").read_text())["licenses"]
    assert card["refused"] == {"license cc by-nc not allowed": 1, "no license recorded": 1}
    assert not {nc, none} & everywhere
    assert "CC0" in card["images_by_license"]
    assert "| CC0 |" in (m / "README.md").read_text()
    # a synth (local) photo needs no author; a Commons one does, unless public domain or CC0
    with pytest.raises(UsageError, match="--licenses 'cc by-xyz'"):
        run_stage(
            "split", split.SplitConfig(scenes=scenes, licenses="cc by,cc by-xyz"), tmp_path / "x"
        )


@settings(max_examples=60, deadline=None)
@given(
    ids=st.lists(st.tuples(st.integers(0, 30), st.integers(0, 30)), max_size=60, unique=True),
    n=st.integers(0, 70),
    seed=st.integers(0, 2**32 - 1),
)
def test_split_samples_the_same_pairs_whatever_order_the_file_holds(
    ids: list[tuple[int, int]], n: int, seed: int
) -> None:
    """A pairs file written in another order (re-mined, merged by another tool) gives the same
    sample, and split's arrow sample equals the pandas one flip and megadepth use."""
    from doppel_data.sampling import sample, sample_table

    frame = pd.DataFrame(
        {
            "image_a": [f"s:{a}" for a, _ in ids],
            "image_b": [f"s:{b}" for _, b in ids],
            "n": range(len(ids)),
        }
    )
    shuffled = frame.sample(frac=1, random_state=seed % 1000)
    want = sample(frame, n, np.random.default_rng(seed))
    for df in (frame, shuffled):
        got = sample_table(
            pa.Table.from_pandas(df, preserve_index=False), n, np.random.default_rng(seed)
        ).to_pandas()
        assert (
            got[["image_a", "image_b"]].values.tolist()
            == want[["image_a", "image_b"]].values.tolist()
        )
    ordered = pa.Table.from_pandas(frame.sort_values(["image_a", "image_b"]), preserve_index=False)
    got = sample_table(ordered, n, np.random.default_rng(seed), presorted=True).to_pandas()
    assert got["n"].tolist() == want["n"].tolist()


@pytest.mark.parametrize(
    "case", ["missing column", "string labels", "truncated", "empty", "unknown image"]
)
def test_split_on_broken_pairs_parquet(dataset: Path, case: str) -> None:
    pairs = dataset / "scenes" / "te" / "pairs.parquet"  # te has no flip (whose marker it feeds)
    where = str(Path("scenes") / "te" / "pairs.parquet")
    if case == "unknown image":  # every pair: whichever split samples names it
        rewrite_parquet(pairs, lambda df: df.assign(image_a="synth:te:ghost"))
        where = "image synth:te:ghost of a pair is not in images.parquet"
    elif case == "missing column":
        rewrite_parquet(pairs, lambda df: df.drop(columns="label"))
    elif case == "string labels":
        rewrite_parquet(pairs, lambda df: df.assign(label=df["label"].astype(str)))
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
    proc = cli(
        "split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "m2", cwd=dataset
    )
    refused(proc, 2, victim.name, "leakage check")


def test_a_photo_a_worker_cannot_decode_is_named(
    synth_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(photo_hashes, "IN_PROCESS", 1)  # every photo to the workers
    scenes = tmp_path / "scenes"
    shutil.copytree(synth_dataset / "scenes", scenes)
    images = pd.read_parquet(scenes / "te" / "images.parquet")
    victim = scenes / "te" / images["local_path"].iloc[0]
    victim.write_bytes(b"not a jpeg")
    config = split.SplitConfig(scenes=scenes, landmarks=synth_dataset / "landmarks.csv")
    with pytest.raises(UsageError, match=f"{victim.name}: can't be decoded for the leakage"):
        run_stage("split", config, tmp_path / "m")


def hashing_counted(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """The files split decodes for its leakage check, as it decodes them (few: in this
    process)."""
    hashed: list[Path] = []
    real = photo_hashes.dhash_chunk

    def counting(files: list[str]) -> list:
        hashed.extend(map(Path, files))
        return real(files)

    monkeypatch.setattr(photo_hashes, "dhash_chunk", counting)
    return hashed


def test_scenes_that_kept_their_hashes_are_split_without_decoding(
    dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Source stages keep each photo's size and dHash in images.parquet: split reads them
    and decodes nothing, writes the sets a split that hashes every file writes, and hashes a
    photo again once its file is not the one its row describes."""
    scenes = dataset / "scenes"
    tables = [*scenes.glob("*/images.parquet"), *scenes.glob("*/flip/images.parquet")]
    assert len(tables) == 5 and all(describe_their_files(t) for t in tables)  # synth, flip
    hashed = hashing_counted(monkeypatch)
    config = split_config(dataset, hash_cache=tmp_path / "cache")
    kept = run_stage("split", config, tmp_path / "a")
    assert hashed == [] and not (tmp_path / "cache").exists()
    test = pd.read_parquet(kept / "test.parquet")
    changed = dataset / test["path_a"].iloc[0]
    Image.open(changed).transpose(Image.Transpose.ROTATE_180).save(changed, quality=90)
    run_stage("split", config, tmp_path / "b")
    assert hashed == [changed]
    hashed.clear()
    Image.open(changed).transpose(Image.Transpose.ROTATE_180).save(changed, quality=90)
    made_before_writers_kept_hashes(scenes)
    again = run_stage("split", config, tmp_path / "c")
    assert len(hashed) > 10 and changed in hashed
    for s in split.SETS:
        assert (again / f"{s}.parquet").read_bytes() == (kept / f"{s}.parquet").read_bytes()


def test_a_second_split_decodes_only_the_photos_changed_since(
    dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """In scenes made before their writers kept hashes, the leakage check's dHashes are kept
    by content outside the dataset: a split of the same scenes into a new folder decodes
    nothing, a photo rewritten since is decoded again, and what the cache gives is what the
    files hash to."""
    made_before_writers_kept_hashes(dataset / "scenes")
    hashed = hashing_counted(monkeypatch)
    config = split_config(dataset, hash_cache=tmp_path / "cache")
    first = run_stage("split", config, tmp_path / "a")
    photos = sorted(set(hashed))
    assert len(photos) > 10 and len(hashed) == len(photos)
    hashed.clear()
    second = run_stage("split", config, tmp_path / "b")
    assert hashed == []
    for s in split.SETS:
        assert (first / f"{s}.parquet").read_bytes() == (second / f"{s}.parquet").read_bytes()
    changed = photos[3]
    Image.open(changed).transpose(Image.Transpose.ROTATE_180).save(changed, quality=90)
    run_stage("split", config, tmp_path / "c")
    assert hashed == [changed]
    cache = pd.read_parquet(tmp_path / "cache" / "dhash-v1.parquet")
    by_key = dict(zip(cache["key"], cache["dhash"], strict=True))
    for photo in photos[:5]:
        stat = photo.stat()
        sha1 = next(k for k in by_key if k.endswith(f":{stat.st_size}:{stat.st_mtime_ns}"))
        assert by_key[sha1] == dhash(photo)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.tuples(st.text(min_size=1), st.integers(0, 2**64 - 1)), unique_by=lambda t: t[0]),
    st.data(),
)
def test_hash_cache_gives_back_what_it_was_given(
    entries: list[tuple[str, int]], data: st.DataObject
) -> None:
    """Every key added comes back with its hash, through the file; others are unknown."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        split_at = data.draw(st.integers(0, len(entries)))
        cache = HashCache(Path(tmp))
        cache.add(
            [k for k, _ in entries[:split_at]],
            np.array([h for _, h in entries[:split_at]], np.uint64),
        )
        cache.save()
        again = HashCache(Path(tmp))
        again.add(
            [k for k, _ in entries[split_at:]],
            np.array([h for _, h in entries[split_at:]], np.uint64),
        )
        again.save()
        asked = [k for k, _ in entries] + ["never added"]
        hashes, known = HashCache(Path(tmp)).lookup(asked)
        assert known.tolist() == [True] * len(entries) + [False]
        assert hashes[:-1].tolist() == [h for _, h in entries]


PAPER_TEST = [s["paper_name"] for s in paper.scenes() if s["split"] == "test"]


@pytest.mark.slow
def test_a_paper_shaped_build_follows_the_split_rules(tmp_path: Path) -> None:
    """16 test scenes named after the paper's and a few training ones, synth, small caps."""
    rows = [(f"t{i:02d}", name, f"synth:{i}", "test") for i, name in enumerate(PAPER_TEST)]
    rows += [(f"r{i}", "", f"synth:{100 + i}", "train") for i in range(3)]
    with open(tmp_path / "lm.csv", "w", encoding="utf-8", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["scene", "paper_name", "category", "split"])
        writer.writerows(rows)
    (tmp_path / "b.toml").write_text(
        "[synth]\nviews = 5\nmislabel = 0\ndifficulty = 0.0\n"
        "[colmap]\nmax_num_features = 1024\n[split]\n"
        "max_pairs = 12\ntest_pairs = 120\n"
        '[matches]\nmatcher = "colmap"\n'
    )
    proc = cli("build", "lm.csv", "--config", "b.toml", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = tmp_path / "out" / "manifest"
    test = pd.read_parquet(m / "test.parquet")
    assert test["scene"].nunique() == 16 and set(test["source"]) == {"natural"}
    per_scene = test.groupby(["scene", "label"]).size().unstack(fill_value=0)
    assert (per_scene[0] == per_scene[1]).all()
    assert len(test) <= 120 and per_scene.sum(axis=1).nunique() <= 2  # an even share each
    for s in ("train", "train_flip"):
        df = pd.read_parquet(m / f"{s}.parquet")
        assert df.groupby("scene").size().max() <= 12
        assert not set(df["scene"]) & set(test["scene"])
    index = pd.read_parquet(m / "matches_colmap.parquet")  # the build's [matches] step
    assert set(index.loc[index["set"] == "test", "pair_id"]) == set(test["pair_id"])
    assert all(Path(f).is_file() for f in index["file"])
    out = cli("compare-paper", m).stdout.splitlines()
    assert not any(ln.startswith("test_scenes:") for ln in out)
    assert not any("missing" in ln and ln.startswith("test scene") for ln in out)


def test_split_says_what_the_filter_took_from_each_scene(mined_scene: Path, tmp_path: Path) -> None:
    """A scene that gives fewer pairs than it has says why, in the log and the card."""
    shutil.copytree(mined_scene, tmp_path / "scenes" / "arch")
    lm = landmarks(tmp_path / "lm.csv", [("arch", "synth:1", "test")])
    args = ["split", "--scenes", tmp_path / "scenes", "--landmarks", lm, "--out"]
    proc = cli(*args, tmp_path / "m")
    assert proc.returncode == 0, proc.stderr
    log = " ".join(proc.stderr.split())
    assert "arch: 2/12 images flagged by the filter (evidence rule): " in log
    assert "(see the report's flagged images, or --include-suspicious)" in log
    card = json.loads((tmp_path / "m" / "card.json").read_text())
    taken = card["flagged"]["arch"]
    assert (taken["images"], taken["judged"], taken["rule"]) == (2, 12, "evidence")
    assert taken["pairs_left_out"] > 0
    test = pd.read_parquet(tmp_path / "m" / "test.parquet")
    assert taken["pairs_kept"] == len(test)
    # the wrong labels the test set is estimated to hold: one photo of a pair misfiled
    doubt = pd.read_parquet(mined_scene / "suspicious.parquet").set_index("image_id")["doubt"]
    da, db = test["image_a"].map(doubt).to_numpy(), test["image_b"].map(doubt).to_numpy()
    noise = card["label_noise"]["test"]
    assert noise["scenes"]["arch"]["pairs"] == noise["judged_pairs"] == len(test)
    assert noise["estimate"] == pytest.approx((da * (1 - db) + db * (1 - da)).mean())
    assert card["label_noise"]["train"] == {"estimate": None, "judged_pairs": 0, "scenes": {}}
    kept = cli(*args, tmp_path / "all", "--include-suspicious")
    assert "images flagged by the filter" not in kept.stderr
    assert json.loads((tmp_path / "all" / "card.json").read_text())["flagged"] == {}


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(0, 2**64 - 1), min_size=1, max_size=30),
    st.lists(st.integers(0, 2**64 - 1), min_size=1, max_size=30),
    st.integers(0, 6),
    st.integers(1, 90),
    st.integers(0, 63),
)
def test_close_pairs_finds_every_pair_within_the_threshold(
    a: list[int], b: list[int], threshold: int, cells: int, bit: int
) -> None:
    """However the comparison is cut in blocks and threads, it finds exactly the pairs a
    brute force finds (a near copy planted, so that there is one)."""
    b[0] = a[-1] ^ (1 << bit)
    want = sorted(
        (i, j, (x ^ y).bit_count())
        for i, x in enumerate(a)
        for j, y in enumerate(b)
        if (x ^ y).bit_count() <= threshold
    )
    ha, hb = np.array(a, np.uint64), np.array(b, np.uint64)
    for threads in (1, 2):
        assert sorted(close_pairs(ha, hb, threshold, cells=cells, threads=threads)) == want


def test_many_flagged_scenes_are_said_in_one_line(caplog: pytest.LogCaptureFixture) -> None:
    """A scene the filter emptied is named; past 20 others, one line sums them up."""
    emptied = split.Flagged("lost", 3, 24, "evidence", 7, 0)
    few = [split.Flagged(f"s{k}", 2, 24, "evidence", 10, 5) for k in range(split.FLAGGED_LINES)]
    with caplog.at_level(logging.INFO, logger=split.log.name):
        split.say_flagged([emptied, *few])
    assert caplog.messages[0].startswith("lost: 3/24 images flagged by the filter")
    assert [m.split(":")[0] for m in caplog.messages[1:]] == [f"s{k}" for k in range(20)]
    caplog.clear()
    many = [*few, split.Flagged("s20", 1, 24, "evidence", 4, 9)]
    with caplog.at_level(logging.INFO, logger=split.log.name):
        split.say_flagged(many)
    assert caplog.messages == [
        "21 scenes: 41 images flagged by the filter, 204 pairs left out, 109 in the sets "
        "(card.json's \"flagged\" has each scene; see the report's flagged images, or "
        "--include-suspicious)"
    ]


def test_a_hash_cache_that_cannot_be_written_costs_a_warning(dataset: Path) -> None:
    """A cache folder that is a file (a read-only home alike): the split goes on and says so
    in one line; the sets are those a writable cache gives."""
    made_before_writers_kept_hashes(dataset / "scenes")  # so that the cache is written to
    (dataset / "blocked").write_text("a file, not a folder")
    args = ["split", "--scenes", "scenes", "--landmarks", "landmarks.csv"]
    proc = cli(*args, "--out", "m2", "--hash-cache", "blocked", cwd=dataset)
    assert proc.returncode == 0, proc.stderr
    said = " ".join(proc.stderr.split())
    assert "dHash cache" in said and "not written" in said and "Traceback" not in said
    for s in split.SETS:
        written = (dataset / "m2" / f"{s}.parquet").read_bytes()
        assert written == (dataset / "manifest" / f"{s}.parquet").read_bytes()


HEXES = st.one_of(
    st.integers(0, 2**64 - 1).map(lambda v: f"{v:016x}"),
    st.text(alphabet="0123456789abcdefABCDEF xg", max_size=18),
    st.none(),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(HEXES, st.one_of(st.none(), st.integers(0, 40)), st.booleans())))
def test_a_kept_hash_counts_only_when_well_formed_and_its_file_unchanged(
    rows: list[tuple[str | None, int | None, bool]],
) -> None:
    """images.parquet's dhash is used for exactly the rows whose value is 16 lower-case hex
    digits and whose file is there with the size ``local_bytes`` gives; every other photo
    is hashed from its file."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "images").mkdir()
        for k, (_, size, exists) in enumerate(rows):
            if exists:
                (folder / "images" / f"{k}.jpg").write_bytes(b"x" * (size or 0))
        images = pa.table(
            {
                "local_path": pa.array([f"images/{k}.jpg" for k in range(len(rows))], pa.string()),
                "local_bytes": pa.array([size for _, size, _ in rows], pa.int64()),
                "dhash": pa.array([value for value, _, _ in rows], pa.string()),
            }
        )
        got = photo_hashes.written(images, folder, "scenes/s/")
    want = [
        (f"scenes/s/images/{k}.jpg", value)
        for k, (value, size, exists) in enumerate(rows)
        if value is not None
        and len(value) == 16
        and all(c in "0123456789abcdef" for c in value)
        and size is not None
        and exists
    ]
    assert list(zip(got["path"].to_pylist(), got["dhash"].to_pylist(), strict=True)) == want
