"""flip, split, validate, export on mined synth scenes: the dataset a trainer reads."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

import doppel_data
from doppel_data import registry
from doppel_data.errors import UsageError
from doppel_data.scene import markers
from doppel_data.scene.folder import Scene, source_id
from doppel_data.stages.export import runner as export
from doppel_data.stages.split import runner as split
from doppel_data.stages.validate import runner as validate


@pytest.fixture(scope="module")
def mined(synth_dataset: Path) -> Path:
    return synth_dataset


def split_config(root: Path, **kw) -> split.SplitConfig:
    return split.SplitConfig(scenes=root / "scenes", landmarks=root / "landmarks.csv", **kw)


def test_flip_pairs_are_mirrored_negatives(mined: Path) -> None:
    pairs = pd.read_parquet(mined / "scenes" / "ta" / "flip" / "pairs.parquet")
    assert len(pairs) == 10 and (pairs["label"] == 0).all() and (pairs["source"] == "flip").all()
    images = pd.read_parquet(mined / "scenes" / "ta" / "flip" / "images.parquet").set_index(
        "image_id"
    )
    orig = pd.read_parquet(mined / "scenes" / "ta" / "images.parquet").set_index("image_id")
    for _, row in pairs.iterrows():
        flipped_id = row[f"image_{row['flipped']}"]
        assert flipped_id.endswith(":flip")
        src = np.asarray(
            Image.open(mined / "scenes" / "ta" / orig.loc[flipped_id[:-5], "local_path"])
        )
        mir = np.asarray(Image.open(mined / "scenes" / "ta" / images.loc[flipped_id, "local_path"]))
        assert np.abs(mir[:, ::-1].astype(int) - src).mean() < 3  # really mirrored (JPEG noise)
    assert (pairs["n_raw_matches"] > 0).any()


def test_split_follows_the_paper_and_is_byte_identical(mined: Path, tmp_path: Path) -> None:
    a = split.run(split_config(mined), tmp_path / "a")
    b = split.run(split_config(mined), tmp_path / "b")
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
    votes = pd.concat(
        [pd.read_parquet(mined / "scenes" / s / "suspicious.parquet") for s in ("ta", "tb", "te")]
    )
    bad = set(votes.loc[votes["flagged"], "image_id"])
    assert bad and not (set(train["image_a"]) | set(train["image_b"])) & bad
    capped = split.run(split_config(mined, max_pairs=10), tmp_path / "c")
    assert pd.read_parquet(capped / "train.parquet").groupby("scene").size().max() <= 10
    validate.run(validate.ValidateConfig(manifest_dir=capped))


def test_split_refuses_leakage(mined: Path, tmp_path: Path) -> None:
    # the same photo, resized and recompressed, filed in a test and a training scene
    scenes = tmp_path / "scenes"
    shutil.copytree(mined / "scenes", scenes)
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
    for stage in ("mine-pairs", "flip"):
        markers.write(
            scenes / "ta",
            stage,
            settings="test",
            inputs=registry.inputs_of(stage, Scene(scenes / "ta")),
        )
    config = split.SplitConfig(scenes=scenes, landmarks=mined / "landmarks.csv")
    with pytest.raises(UsageError, match="look like the same photo"):
        split.run(config, tmp_path / "m")
    lm = tmp_path / "lm.csv"
    lm.write_text(
        (mined / "landmarks.csv").read_text().replace("tb,synth:2,train", "tb,synth:2,test")
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "doppel_data.cli",
            "split",
            "--scenes",
            str(mined / "scenes"),
            "--landmarks",
            str(lm),
            "--out",
            str(tmp_path / "n"),
            "--phash-threshold",
            "0",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr  # tb is now a test scene: no training use of it
    lm.write_text("scene,category,split\nta,x,train\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "doppel_data.cli",
            "split",
            "--scenes",
            str(mined / "scenes"),
            "--landmarks",
            str(lm),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "not in" in proc.stderr and "Traceback" not in proc.stderr


def test_validate_names_each_problem(mined: Path, tmp_path: Path) -> None:
    out = split.run(split_config(mined), tmp_path / "m")
    test = pd.read_parquet(out / "test.parquet")
    test.loc[0, "label"] = 1 - test.loc[0, "label"]
    test.to_parquet(out / "test.parquet")
    train = pd.read_parquet(out / "train.parquet")
    (out / "data" / "scenes").unlink()
    (out / "data" / "scenes").mkdir()
    pd.concat([train, train.iloc[:1]]).to_parquet(out / "train.parquet")
    with pytest.raises(validate.InvalidManifest) as e:
        validate.run(validate.ValidateConfig(manifest_dir=out))
    text = str(e.value)
    assert "test: scene te has" in text and "(must be balanced)" in text
    assert f"train: pair {train['pair_id'].iloc[0]} is listed twice" in text
    assert "image file missing: data/scenes/" in text


def test_export_reads_like_the_official_loader(mined: Path, tmp_path: Path) -> None:
    manifest = split.run(split_config(mined), tmp_path / "m")
    out = export.run(export.ExportConfig(manifest_dir=manifest), tmp_path / "export")
    train = pd.read_parquet(manifest / "train.parquet")
    flips = pd.read_parquet(manifest / "train_flip.parquet")
    sets = [("train_pairs_noflip", "train_set_noflip"), ("train_pairs_flip", "train_set_flip")]
    for name, folder in [*sets, ("test_pairs", "test_set")]:
        pairs_info = np.load(out / "pairs_metadata" / f"{name}.npy", allow_pickle=True)
        assert pairs_info.dtype == object and pairs_info.shape[1] == 4
        for idx in range(len(pairs_info)):
            name0, name1, label, num_matches = pairs_info[idx]  # the official loader's line
            for n in (name0, name1):
                assert Image.open(out / "images" / folder / n).size[0] > 0
            assert label in (0, 1) and int(num_matches) >= 0
            if "_flip" in name0 or "flip_" in name0 or "_flip" in name1 or "flip_" in name1:
                assert label == 0
    flip_rows = np.load(out / "pairs_metadata" / "train_pairs_flip.npy", allow_pickle=True)
    assert len(flip_rows) == len(pd.concat([train, flips]).drop_duplicates("pair_id"))
    assert len(
        np.load(out / "pairs_metadata" / "train_pairs_noflip.npy", allow_pickle=True)
    ) == len(train)


def test_export_credits_every_image_file(mined: Path, tmp_path: Path) -> None:
    manifest = split.run(split_config(mined), tmp_path / "m")
    out = export.run(export.ExportConfig(manifest_dir=manifest), tmp_path / "export")
    credits = pd.read_csv(out / "credits.csv", keep_default_na=False)
    files = sorted(str(p.relative_to(out)) for p in (out / "images").rglob("*.jpg"))
    assert sorted(credits["path"]) == files and credits["path"].is_unique
    images = pd.concat(
        pd.read_parquet(mined / "scenes" / s / "images.parquet") for s in ("ta", "tb", "te")
    ).set_index("sha1")
    for r in credits.itertuples(index=False):
        assert r.derived == ("/flip_images/" in r.path)  # a mirror says it was modified
        assert (r.source, r.license, r.author) == ("synth", "CC0", "doppel-data synth")
        assert r.sha1 in images.index  # the original's sha1, for a mirror too
    text = (out / "CREDITS.md").read_text()
    assert f"## CC0 ({len(credits)} files)" in text and "| CC0 | " in text
    assert text.count("(mirrored: modified from the original)") == credits["derived"].sum() > 0


def test_licenses_decide_which_images_may_enter_a_set(mined: Path, tmp_path: Path) -> None:
    scenes = tmp_path / "scenes"
    shutil.copytree(mined / "scenes", scenes)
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
    for stage in ("mine-pairs", "flip"):
        markers.write(
            scenes / "ta",
            stage,
            settings="test",
            inputs=registry.inputs_of(stage, Scene(scenes / "ta")),
        )
    config = split.SplitConfig(scenes=scenes, landmarks=mined / "landmarks.csv")
    m = split.run(config, tmp_path / "m")
    rows = pd.concat(pd.read_parquet(m / f"{s}.parquet") for s in split.SETS)
    everywhere = set(rows["image_a"].map(source_id)) | set(rows["image_b"].map(source_id))
    card = json.loads((m / "card.json").read_text())["licenses"]
    assert card["refused"] == {"license cc by-nc not allowed": 1, "no license recorded": 1}
    assert not {nc, none} & everywhere
    assert "CC0" in card["images_by_license"]
    assert "| CC0 |" in (m / "README.md").read_text()
    # a synth (local) photo needs no author; a Commons one does, unless public domain or CC0
    with pytest.raises(UsageError, match="--licenses 'cc by-xyz'"):
        split.run(split.SplitConfig(scenes=scenes, licenses="cc by,cc by-xyz"), tmp_path / "x")


@pytest.mark.parametrize(
    ("image_id", "lic", "artist", "why"),
    [
        ("commons:1", "CC BY-SA 4.0", "A", None),
        ("commons:2", "CC BY-SA 4.0", None, "no author recorded (cc by-sa needs one)"),
        ("commons:3", "Public domain", None, None),
        ("commons:4", "CC0", "", None),
        ("commons:5", "CC BY-NC 2.0", "A", "license cc by-nc not allowed"),
        ("commons:6", None, "A", "no license recorded"),
        ("commons:7", "Attribution only", "A", "license 'Attribution only' not known"),
        ("folder:x.jpg", "own photo", None, None),
        ("synth:s:1", "CC0", None, None),
        ("megadepth:0001:x.jpg", "MegaDepth (see its terms)", None, None),
    ],
)
def test_license_rule(image_id: str, lic: str | None, artist: str | None, why: str | None) -> None:
    from collections import namedtuple

    from doppel_data.publish.licenses import DEFAULT_LICENSES, allowed_families, refusals

    row = namedtuple("row", "image_id license artist")(image_id, lic, artist)
    assert refusals([row], allowed_families(DEFAULT_LICENSES)).get(image_id) == why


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
