"""Geometry as a second labeller, end to end: synth renders carry EXIF GPS and heading of a
camera on their true side, import-folder reads them from a flat folder, conflicts with the
category are caught, and the mislabel filter never flags an image both sources agree on."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

from doppel_data.errors import UsageError
from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.sources.config import ImportConfig, SynthConfig
from tests.conftest import W
from tests.helpers import cli, run_stage

LAT, LON = 48.8738, 2.2950


def images(scene: Path) -> pd.DataFrame:
    return pd.read_parquet(scene / "images.parquet").set_index("image_id")


def test_geometry_labels_every_render_with_its_true_side(tmp_path: Path) -> None:
    config = SynthConfig(
        scene="g", seed=4, views=6, mislabel=3, difficulty=0.0, width=W, lat=LAT, lon=LON
    )
    df = images(run_stage("synth", config, tmp_path))
    assert df["geo_source"].eq("exif").all() and df["camera_heading"].between(0, 360).all()
    assert (df["geo_direction"] == df["true_direction"]).all()
    wrong = df["direction_rule"].str.contains("planted")
    assert wrong.sum() == 3
    # a planted mislabel is a conflict: no label (the default --on-conflict skip)
    assert (df.loc[wrong, "label_source"] == "conflict").all()
    assert df.loc[wrong, "direction"].isna().all()
    assert (df.loc[~wrong, "label_source"] == "both").all()
    assert (df.loc[~wrong, "direction"] == df.loc[~wrong, "true_direction"]).all()
    # trusting geometry settles every conflict on the truth
    trust = run_stage(
        "synth",
        SynthConfig(**{**config.__dict__, "scene": "h", "on_conflict": "geometry"}),
        tmp_path,
    )
    got = images(trust)
    assert (got["direction"] == got["true_direction"]).all()


def test_without_a_position_geometry_is_off(tmp_path: Path) -> None:
    df = images(
        run_stage(
            "synth", SynthConfig(scene="n", seed=1, views=2, difficulty=0.0, width=W), tmp_path
        )
    )
    assert df["camera_lat"].isna().all() and (df["label_source"] == "category").all()


def test_filter_never_flags_what_both_sources_agree_on(tmp_path: Path) -> None:
    """At the default difficulty the two facades match so well that the paper's vote
    out-votes correct images (the margin rule, the default, does not); geometry's agreement
    keeps them."""
    plain = SynthConfig(scene="p", seed=2, views=6, width=W)
    scene = run_stage("synth", plain, tmp_path / "plain")
    run_stage("mine-pairs", mine.MineConfig(), scene)
    assert pd.read_parquet(scene / "suspicious.parquet")["flagged"].sum() == 0  # margin
    run_stage("mine-pairs", mine.MineConfig(rule="paper"), scene)
    flagged_plain = pd.read_parquet(scene / "suspicious.parquet")["flagged"].sum()
    geo = run_stage(
        "synth", SynthConfig(**{**plain.__dict__, "lat": LAT, "lon": LON}), tmp_path / "geo"
    )
    run_stage("mine-pairs", mine.MineConfig(rule="paper"), geo)
    suspicious = pd.read_parquet(geo / "suspicious.parquet").set_index("image_id")
    both = images(geo)["label_source"] == "both"
    assert both.all()
    assert not suspicious.loc[both[both].index, "flagged"].any()
    assert flagged_plain > 0  # the paper's vote alone does flag correct images here
    assert suspicious["kept_by_geometry"].sum() >= 1  # ... which geometry's agreement kept


def test_flat_folder_of_phone_photos_is_labelled_by_geometry(tmp_path: Path) -> None:
    made = run_stage(
        "synth",
        SynthConfig(scene="s", seed=5, views=4, difficulty=0.0, width=W, lat=LAT, lon=LON),
        tmp_path / "made",
    )
    truth = images(made)
    root = tmp_path / "phone"
    (root / "Nordseite").mkdir(parents=True)
    for k, row in enumerate(truth.itertuples()):
        # three in a direction folder: two right, one wrong (a planted conflict); the rest flat
        if k in (0, 1):
            dest = root / "Nordseite" / f"{k}.jpg" if row.true_direction == "north" else None
        elif k == 7:
            dest = root / "Nordseite" / f"{k}.jpg"  # a south photo filed as north
        else:
            dest = root / f"{k}.jpg"
        shutil.copy(made / row.local_path, dest or root / f"{k}.jpg")
    scene = run_stage(
        "import-folder", ImportConfig(root=root, scene="phone", lat=LAT, lon=LON), tmp_path
    )
    df = pd.read_parquet(scene / "images.parquet").set_index("title")
    by_name = {f"{k}.jpg": t for k, t in enumerate(truth["true_direction"])}
    for title, row in df.iterrows():
        want = by_name[Path(title).name]
        assert row["geo_direction"] == want, title
        if title.startswith("Nordseite/") and want != "north":
            assert row["label_source"] == "conflict" and pd.isna(row["direction"])
        elif title.startswith("Nordseite/"):
            assert row["label_source"] == "both" and row["direction"] == "north"
        else:
            assert row["label_source"] == "geometry" and row["direction"] == want
    # the geometry-only photos enter mining
    pairs = pd.read_parquet(run_stage("mine-pairs", mine.MineConfig(), scene))
    flat = set(df.index[df["label_source"] == "geometry"].map(lambda t: f"folder:{t}"))
    assert flat <= set(pairs["image_a"]) | set(pairs["image_b"])


def test_lat_without_lon_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="--lat without --lon"):
        SynthConfig(lat=1.0).check()
    out = cli("synth", "--lat", "1", "--out", "out", cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "--lat without --lon" in out.stderr and not (tmp_path / "out").exists()


def test_conflicts_are_reviewed_counted_and_kept_out_of_manifests(tmp_path: Path) -> None:
    from doppel_data.stages.report import runner as report
    from doppel_data.stages.review import catalog
    from doppel_data.stages.split import runner as split
    from doppel_data.stages.validate import runner as validate

    scenes = tmp_path / "scenes"
    config = SynthConfig(
        scene="g", seed=4, views=6, mislabel=3, difficulty=0.0, width=W, lat=LAT, lon=LON
    )
    scene = run_stage("synth", config, scenes)
    run_stage("mine-pairs", mine.MineConfig(), scene)
    df = images(scene)
    conflicts = set(df.index[df["label_source"] == "conflict"])
    assert len(conflicts) == 3
    # the review page queues each conflict with what both sources said
    items = catalog.items(catalog.load(scenes), 4)
    queued = {it["image_id"]: it for it in items if it["kind"] == "image"}
    assert conflicts <= set(queued)
    assert all("conflict: category" in queued[i]["note"] for i in conflicts)
    pairs = pd.read_parquet(scene / "pairs.parquet")
    touching = pairs["image_a"].isin(conflicts) | pairs["image_b"].isin(conflicts)
    assert pairs.loc[touching, "label"].isna().all()  # no pair of a conflict carries a label
    # a review settles one conflict on its true side
    settled = sorted(conflicts)[0]
    csv = tmp_path / "d.csv"
    csv.write_text(
        "scene,kind,image_id,image_a,image_b,decision,direction\n"
        f"g,image,{settled},,,move,{df.loc[settled, 'true_direction']}\n"
    )
    out = cli("review", str(scenes), "--import", str(csv))
    assert out.returncode == 0, out.stderr
    run_stage("mine-pairs", mine.MineConfig(), scene)
    lm = tmp_path / "lm.csv"
    lm.write_text("scene,category,split\ng,synth:4,train\n")
    manifest = run_stage("split", split.SplitConfig(scenes=scenes, landmarks=lm), tmp_path / "m")
    run_stage("validate", validate.ValidateConfig(manifest_dir=manifest))
    train = pd.concat(pd.read_parquet(manifest / f"{s}.parquet") for s in split.SETS)
    used = set(train["image_a"]) | set(train["image_b"])
    assert not (conflicts - {settled}) & used  # the unreviewed conflicts are in no set
    index = run_stage("report", report.ReportConfig(manifest_dir=manifest), tmp_path / "r")
    import json

    got = json.loads((index.parent / "report.json").read_text())["labels"]["g"]
    assert (got["both"], got["conflict"], got["review"]) == (len(df) - 3, 2, 1)
    assert got["agreement"] == pytest.approx((len(df) - 3) / len(df), abs=1e-4)
    assert "Labels by source" in index.read_text()
    assert got["kept_by_geometry"] == int(
        pd.read_parquet(scene / "suspicious.parquet")["kept_by_geometry"].sum()
    )
    # a conflict that enters a manifest anyway (an edited images.parquet) is named
    pair = train[train["source"] == "natural"].iloc[0]
    edited = pd.read_parquet(scene / "images.parquet")
    edited.loc[edited["image_id"] == pair["image_a"], ["label_source", "direction"]] = (
        "conflict",
        None,
    )
    edited.to_parquet(scene / "images.parquet")
    problems = validate.problems(manifest)
    assert any("category and geometry disagree" in p and pair["pair_id"] in p for p in problems)


def test_landmark_lists_carry_the_position_to_every_source(tmp_path: Path) -> None:
    from doppel_data.labels.landmarks import read_landmarks
    from doppel_data.stages.build.tasks import source_stage

    lm = tmp_path / "lm.csv"
    lm.write_text(
        "scene,category,split,lat,lon\na,synth:1,train,48.87,2.29\n"
        "b,folder:/photos,train,,\nc,Some category,test,-33.8,151.2\n"
    )
    rows = {r["scene"]: r for r in read_landmarks(lm)}
    _, a = source_stage(rows["a"], {})
    _, b = source_stage(rows["b"], {})
    _, c = source_stage(rows["c"], {})
    assert (a.lat, a.lon, b.lat, c.lat, c.lon) == (48.87, 2.29, None, -33.8, 151.2)
    for bad in ("48.87,", "95,2", "north,2"):
        lm.write_text(f"scene,category,split,lat,lon\na,synth:1,train,{bad}\n")
        with pytest.raises(UsageError, match=r"lm\.csv:2: lat"):
            read_landmarks(lm)
