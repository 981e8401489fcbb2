"""``geo-pairs``: pairs labelled by where the cameras stood, on scenes whose poses are known:
synth renders (their EXIF GPS and heading are their true cameras) in a street whose look-alike
facades face each other, and in a layout whose sides are far apart; the same photos through a
CSV and through Mapillary-shaped records; real photos from ../shared/data posed by the test."""

from __future__ import annotations

import csv
import io
import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from doppel_data.labels.exif import from_image_bytes
from doppel_data.labels.poses import PoseRule, horizontal_fov, local_metres, verdict
from doppel_data.scene import markers
from tests.helpers import cli, refused

pytestmark = pytest.mark.slow
LAT, LON = 48.8530, 2.3499
FAST = ("--max-num-features", "1024")


def _ok(*args: object, cwd: Path | None = None) -> str:
    proc = cli(*args, cwd=cwd)
    assert proc.returncode == 0, (args, proc.stderr[-3000:])
    return proc.stderr


@pytest.fixture(scope="module")
def street(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synth street: two look-alike facades facing each other across it, 5 views each."""
    out = tmp_path_factory.mktemp("geo")
    _ok("synth", "--scene", "street", "--layout", "street", "--lat", LAT, "--lon", LON,
        "--views", 5, "--difficulty", 0.5, "--width", 320, "--seed", 4, "--out", out)  # fmt: skip
    _ok("geo-pairs", out / "street", *FAST)
    return out / "street"


def true_poses(scene: Path) -> pd.DataFrame:
    """Each photo's camera as its own file says (EXIF GPS, heading, 35 mm focal length)."""
    rows = []
    for path in sorted((scene / "images").glob("*.jpg")):
        data = path.read_bytes()
        camera = from_image_bytes(data)
        with Image.open(io.BytesIO(data)) as im:
            focal = im.getexif().get_ifd(0x8769).get(0xA405)
            size = im.size
        rows.append(
            {
                "local_path": f"images/{path.name}",
                "lat": camera.lat,
                "lon": camera.lon,
                "heading": camera.heading,
                "fov": horizontal_fov(*size, focal) if focal else 60.0,
            }
        )
    return pd.DataFrame(rows)


RULE = PoseRule()


def rule_verdicts(poses: pd.DataFrame, rule: PoseRule = RULE) -> dict[frozenset, int]:
    """The rule on every pair of the true poses (all pairs: no tree)."""
    xy = local_metres(poses["lat"], poses["lon"])
    h, f = poses["heading"].to_numpy(), poses["fov"].to_numpy()
    i, j = np.array(list(itertools.combinations(range(len(poses)), 2))).T
    label, _ = verdict(xy[i], h[i], f[i], xy[j], h[j], f[j], rule)
    paths = poses["local_path"].to_numpy()
    ends = zip(i, j, label, strict=True)
    return {frozenset((paths[a], paths[b])): int(k) for a, b, k in ends if k >= 0}


def written(scene: Path) -> dict[frozenset, int]:
    pairs = pd.read_parquet(scene / "pairs.parquet")
    images = pd.read_parquet(scene / "images.parquet").set_index("image_id")["local_path"]
    return {
        frozenset((images[a], images[b])): int(k)
        for a, b, k in zip(pairs["image_a"], pairs["image_b"], pairs["label"], strict=True)
    }


def test_labels_are_the_rules_verdict_on_the_true_poses(street: Path) -> None:
    truth = rule_verdicts(true_poses(street))
    assert written(street) == truth
    assert set(truth.values()) == {0, 1}  # a street gives both
    pairs = pd.read_parquet(street / "pairs.parquet")
    summary = markers.read(street, "geo-pairs")["summary"]
    negatives = pairs[pairs["label"] == 0]
    assert summary["hard_negatives"] == int(negatives["verified"].sum()) > 0  # doppelgangers
    assert summary["positives_unverified"] == int((~pairs[pairs["label"] == 1]["verified"]).sum())
    assert (summary["rule"], summary["max_distance"], summary["opposite"]) == ("poses", 30, 160)
    geo = pd.read_parquet(street / "geo_pairs.parquet")
    assert len(geo) == len(pairs) and (geo.loc[geo["label"] == 0, "turn"] >= 160).all()
    assert (geo.loc[geo["label"] == 1, "overlap"] >= 0.3).all()


def test_sides_far_apart_make_no_negative(tmp_path: Path) -> None:
    _ok("synth", "--scene", "apart", "--lat", LAT, "--lon", LON, "--views", 6,
        "--difficulty", 0.5, "--width", 320, "--out", tmp_path)  # fmt: skip
    scene = tmp_path / "apart"
    truth = rule_verdicts(true_poses(scene))
    assert 0 not in truth.values()  # 80 m and more between the two sides' cameras
    _ok("geo-pairs", scene, *FAST)
    assert written(scene) == truth


def _flat_copy(street: Path, root: Path) -> list[Path]:
    """The street's photos in one flat folder, named as Mapillary ids are (``<id>.jpg``)."""
    root.mkdir()
    out = []
    for k, path in enumerate(sorted((street / "images").glob("*.jpg"))):
        shutil.copyfile(path, root / f"{1000 + k}.jpg")
        out.append(root / f"{1000 + k}.jpg")
    return out


def test_a_csv_and_mapillary_records_give_the_same_pairs(street: Path, tmp_path: Path) -> None:
    root = tmp_path / "photos"
    files = _flat_copy(street, root)
    poses = true_poses(street)
    with open(tmp_path / "poses.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["file", "lat", "lon", "heading", "fov"])
        for path, (_, p) in zip(files, poses.iterrows(), strict=True):
            w.writerow([path.name, p["lat"], p["lon"], p["heading"], p["fov"]])
    records = [
        {
            "id": path.stem,
            "computed_geometry": {"type": "Point", "coordinates": [p["lon"], p["lat"]]},
            "computed_compass_angle": p["heading"],
            "captured_at": 1_700_000_000_000 + 10_000 * k,
            "sequence": "seq1",
            "camera_type": "perspective",
            "camera_parameters": [0.5 / np.tan(np.radians(p["fov"]) / 2), 0.0, 0.0],
            "width": 320,
            "height": 240,
        }
        for k, (path, (_, p)) in enumerate(zip(files, poses.iterrows(), strict=True))
    ]
    (tmp_path / "records.json").write_text(json.dumps(records))
    by_name = {}
    for name, poses_file in (("csv", "poses.csv"), ("json", "records.json")):
        log = _ok("import-folder", root, "--scene", name, "--out", tmp_path / "scenes",
                  "--poses", tmp_path / poses_file)  # fmt: skip
        assert "0 disagree" in log  # the files say what each photo's EXIF says
        scene = tmp_path / "scenes" / name
        _ok("geo-pairs", scene, *FAST)
        images = pd.read_parquet(scene / "images.parquet").set_index("local_path")["title"]
        by_name[name] = {frozenset(images[p] for p in k): v for k, v in written(scene).items()}
    assert by_name["csv"] == by_name["json"]
    names = {f"images/{p.name}": f"{1000 + k}.jpg" for k, p in
             enumerate(sorted((street / "images").glob("*.jpg")))}  # fmt: skip
    assert by_name["csv"] == {frozenset(names[p] for p in k): v for k, v in written(street).items()}


def test_the_file_wins_over_exif_and_disagreements_are_counted(
    street: Path, tmp_path: Path
) -> None:
    root = tmp_path / "photos"
    files = _flat_copy(street, root)
    poses = true_poses(street)
    with open(tmp_path / "poses.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["file", "lat", "lon", "heading"])
        for k, (path, (_, p)) in enumerate(zip(files, poses.iterrows(), strict=True)):
            lat = p["lat"] + (0.001 if k == 0 else 0.0)  # 111 m north of its EXIF
            w.writerow([path.name, lat, p["lon"], "" if k == 1 else p["heading"]])
    log = _ok("import-folder", root, "--scene", "s", "--out", tmp_path / "scenes",
              "--poses", tmp_path / "poses.csv")  # fmt: skip
    assert "1 disagree" in log and "9/10 photos have a position and heading" in log
    images = pd.read_parquet(tmp_path / "scenes" / "s" / "images.parquet")
    first = images[images["title"] == files[0].name].iloc[0]
    assert first["camera_lat"] == pytest.approx(poses["lat"][0] + 0.001)
    assert first["geo_source"] == "csv"


def test_real_photos_posed_back_to_back(shared_data: Path, tmp_path: Path) -> None:
    """Ten photos of one facade, posed by the test in two rows of cameras back to back: the
    pairs across the rows are negatives by the rule, and they verify (one facade): exactly
    the hard doppelganger negatives the set exists for."""
    root = tmp_path / "photos"
    root.mkdir()
    sources = sorted((shared_data / "sacre_coeur").glob("*.jpg"))
    rows = []
    for k, path in enumerate(sources):
        shutil.copyfile(path, root / path.name)
        north = k < 5
        east, across = 3.0 * (k % 5), 0.0 if north else -2.0
        lat = LAT + np.degrees(across / 6_371_008.8)
        lon = LON + np.degrees(east / (6_371_008.8 * np.cos(np.radians(LAT))))
        rows.append([path.name, lat, lon, 0.0 if north else 180.0, 60.0])
    with open(tmp_path / "poses.csv", "w", newline="") as f:
        csv.writer(f).writerows([["file", "lat", "lon", "heading", "fov"], *rows])
    _ok("import-folder", root, "--scene", "real", "--out", tmp_path, "--poses",
        tmp_path / "poses.csv")  # fmt: skip
    scene = tmp_path / "real"
    _ok("geo-pairs", scene)
    poses = pd.read_parquet(scene / "images.parquet")
    names = {"camera_lat": "lat", "camera_lon": "lon", "camera_heading": "heading"}
    truth = rule_verdicts(poses.rename(columns={**names, "camera_fov": "fov"}))
    assert written(scene) == truth
    assert sum(v == 0 for v in truth.values()) == 25 and sum(v == 1 for v in truth.values()) > 0
    summary = markers.read(scene, "geo-pairs")["summary"]
    assert summary["hard_negatives"] > 0


def test_bad_poses_are_one_line_and_nothing_is_marked(street: Path, tmp_path: Path) -> None:
    root = tmp_path / "photos"
    _flat_copy(street, root)
    (tmp_path / "p.csv").write_text("file,lat,lon,heading\n1000.jpg,95,2.3,10\n")
    out = tmp_path / "scenes"
    refused(cli("import-folder", root, "--scene", "s", "--out", out, "--poses",
                tmp_path / "p.csv"), 2, "p.csv:2", "latitude 95")  # fmt: skip
    assert not (out / "s" / ".doppel" / "import-folder.json").exists()
    refused(cli("geo-pairs", street, "--max-turn", 170), 2, "--max-turn", "--opposite")


def test_split_export_and_report_take_a_geo_paired_scene(
    street: Path, synth_dataset: Path, tmp_path: Path
) -> None:
    root = tmp_path / "ds"
    shutil.copytree(synth_dataset, root, symlinks=True)
    shutil.copytree(street, root / "scenes" / "street")
    _ok("flip", root / "scenes" / "street", "--max-pairs", 4, *FAST)
    lm = root / "landmarks.csv"
    lm.write_text(lm.read_text() + "street,Some street,train\n")
    from doppel_data.stages.export.config import FORMATS

    steps = [
        ("split", "--scenes", "scenes", "--landmarks", "landmarks.csv", "--out", "m"),
        ("validate", "m"),
        ("report", "m", "--out", "report"),
        ("matches", "m", "--matcher", "colmap", "--cache", "cache"),
    ]
    for fmt in FORMATS:  # every export format takes it
        matched = ("--matches", "colmap") if fmt in ("doppelgangers", "hloc") else ()
        steps += [("export", "m", "--format", fmt, *matched, "--out", fmt)]
    steps.append(("validate", "--export", "doppelgangers"))
    for args in steps:
        _ok(*args, cwd=root)
    train = pd.read_parquet(root / "m" / "train.parquet")
    ours = train[train["scene"] == "street"]
    assert set(ours["label"]) == {0, 1}
    assert (root / "report" / "index.html").is_file()
    assert list((root / "report").rglob("*street*map*.png"))
    assert "street_camera_map.png" in (root / "report" / "index.html").read_text()
    # its pair labels came from the poses, and the report says so: a source of their own
    report = json.loads((root / "report" / "report.json").read_text())
    geo = pd.read_parquet(root / "scenes" / "street" / "geo_pairs.parquet")
    assert report["labels"]["street"]["pose"] == {
        "pairs": len(geo),
        "positives": int((geo["label"] == 1).sum()),
        "negatives": int((geo["label"] == 0).sum()),
    }
    assert all(d["pose"] is None for s, d in report["labels"].items() if s != "street")
    page = (root / "report" / "index.html").read_text()
    assert "pairs by pose (+ / -)" in page and "Pairs by pose: pairs that geo-pairs" in page
    # readable: at least 800 px wide and a third as tall, whatever the street's extent
    (found,) = (root / "report").rglob("street_camera_map.png")
    with Image.open(found) as im:
        assert im.width >= 800 and im.height >= im.width / 3, im.size
    # review reads it as a judged scene: nothing flagged, its pairs there
    from doppel_data.stages.review import catalog

    seen = catalog.load(root / "scenes")["street"]
    assert not seen.suspicious["flagged"].any() and len(seen.suspicious) == 10


def test_a_build_geo_pairs_a_posed_folder(street: Path, tmp_path: Path) -> None:
    root = tmp_path / "photos"
    files = _flat_copy(street, root)
    lm = tmp_path / "lm.csv"
    lm.write_text(
        f"scene,category,split,poses\nstreet,folder:{root},train,exif\nsc,synth:3,test,\n"
    )
    (tmp_path / "b.toml").write_text(
        "[synth]\nviews = 4\ndifficulty = 0.0\nwidth = 320\n\n"
        "[colmap]\nmax_num_features = 1024\n\n[flip]\nmax_pairs = 4\n"
    )
    out = tmp_path / "out"
    _ok("build", lm, "--config", tmp_path / "b.toml", "--out", out)
    summary = json.loads((out / "build.json").read_text())
    assert [r["stage"] for r in summary["scenes"]["street"]] == ["source", "geo-pairs", "flip"]
    scene = out / "scenes" / "street"
    images = pd.read_parquet(scene / "images.parquet").set_index("local_path")["title"]
    got = {frozenset(images[p] for p in k): v for k, v in written(scene).items()}
    names = {f"images/{p.name}": f.name for p, f in
             zip(sorted((street / "images").glob("*.jpg")), files, strict=True)}  # fmt: skip
    assert got == {frozenset(names[p] for p in k): v for k, v in written(street).items()}


def _street_cameras(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, pd.Series]:
    """Cameras along a street 24 m long and 3 m wide, facing its two sides, each paired
    with its next three."""
    rng = np.random.default_rng(seed)
    xy = np.c_[np.linspace(-12, 12, n), rng.uniform(-1.5, 1.5, n)]
    heading = np.where(np.arange(n) % 2, 0.0, 180.0)
    ends = np.array([(i, j) for i in range(n) for j in range(i + 1, min(n, i + 4))])
    labels = pd.Series((heading[ends[:, 0]] == heading[ends[:, 1]]).astype(int))
    return xy, heading, ends, labels


@pytest.mark.parametrize("cameras", [24, 1500])
def test_the_camera_map_of_a_street_is_readable(cameras: int, tmp_path: Path) -> None:
    """A 24 m by 3 m street: the legend beside the plot (not over a camera), a scale bar in
    metres, north marked; a collection of thousands draws its pairs as a density."""
    from matplotlib.image import AxesImage

    from doppel_data.stages.report import plots

    xy, heading, ends, labels = _street_cameras(cameras)
    fig = plots.camera_figure(xy, heading, ends, labels, "street")
    fig.canvas.draw()
    (ax,) = fig.axes
    box, legend = ax.get_window_extent(), ax.get_legend().get_window_extent()
    assert legend.x0 >= box.x1  # outside the plot, so over no camera
    points = ax.transData.transform(xy)
    assert not ((points[:, 0] >= legend.x0) & (points[:, 0] <= legend.x1)).any()
    texts = [t.get_text() for t in ax.texts]
    assert "N" in texts and any(
        t.endswith(" m") and t[:-2].replace(".", "").isdigit() for t in texts
    )
    assert box.height >= box.width / 3  # the plot itself, not only the page around it
    density = [a for a in ax.get_children() if isinstance(a, AxesImage)]
    if cameras > 1000:
        assert len(ends) > plots.MAP_LINES_MAX and density and len(ax.lines) < 10
    else:
        assert not density and len(ax.lines) >= len(ends)
    plots._save(fig, tmp_path / "map.png")
    with Image.open(tmp_path / "map.png") as im:
        assert im.width >= 800 and im.height >= im.width / 3, im.size
