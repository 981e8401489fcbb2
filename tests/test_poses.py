"""The pose rule (``labels/poses.py``) and the pose files (``labels/pose_files.py``): property
tests of the rule's symmetries, fixed cases of what it must call a pair, and pose files read
back as they were written."""

from __future__ import annotations

import csv
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from doppel_data.errors import UsageError
from doppel_data.labels import pose_files
from doppel_data.labels.poses import PoseRule, candidate_pairs, cone_overlap, verdict

RULE = PoseRule()
coord = st.floats(-40, 40, allow_nan=False)
angle = st.floats(0, 360, allow_nan=False, exclude_max=True)
fov = st.floats(20, 120, allow_nan=False)
camera = st.tuples(coord, coord, angle, fov)


def _verdict(a, b, rule: PoseRule = RULE) -> tuple[int, float]:
    label, overlap = verdict(
        np.array([a[:2]]), np.array([a[2]]), np.array([a[3]]),
        np.array([b[:2]]), np.array([b[2]]), np.array([b[3]]),
        rule,
    )  # fmt: skip
    return int(label[0]), float(overlap[0])


def _near_edge(a, b, rule: PoseRule = RULE) -> bool:
    """A pair within rounding of one of the rule's thresholds (where a rotation may tip it)."""
    d = math.dist(a[:2], b[:2])
    t = abs((a[2] - b[2] + 180) % 360 - 180)
    overlap = _verdict(a, b, rule)[1]
    edges = [
        (d, rule.max_distance),
        (d, rule.near),
        (t, rule.max_turn),
        (t, rule.opposite),
        (overlap, rule.min_overlap),
    ]
    return any(abs(x - edge) < 1e-6 for x, edge in edges)


@settings(max_examples=300, deadline=None)
@given(camera, camera)
def test_the_rule_is_symmetric_and_never_both(a, b) -> None:
    ab, ba = _verdict(a, b), _verdict(b, a)
    assert ab[0] == ba[0] and ab[1] == pytest.approx(ba[1], abs=1e-12)
    assert ab[0] in (-1, 0, 1)  # one verdict: never a positive and a negative at once
    if ab[0] == 1:
        assert math.dist(a[:2], b[:2]) <= RULE.max_distance and ab[1] >= RULE.min_overlap
    if ab[0] == 0:
        assert math.dist(a[:2], b[:2]) <= RULE.near


@settings(max_examples=300, deadline=None)
@given(camera, camera, angle, coord, coord)
def test_turning_or_moving_the_whole_scene_changes_nothing(a, b, spin, dx, dy) -> None:
    """North is arbitrary: rotating every heading (and the positions with them) by one angle,
    or moving everything, gives the same verdict and overlap."""
    assume(not _near_edge(a, b))

    def moved(c):
        r = math.radians(spin)
        x, y = c[0] * math.cos(r) + c[1] * math.sin(r), -c[0] * math.sin(r) + c[1] * math.cos(r)
        return (x + dx, y + dy, (c[2] + spin) % 360, c[3])

    before, after = _verdict(a, b), _verdict(moved(a), moved(b))
    assert before[0] == after[0]
    assert before[1] == pytest.approx(after[1], abs=1e-9)


@pytest.mark.parametrize(
    ("a", "b", "label"),
    [
        ((0, 0, 10, 60), (2, 1, 20, 60), 1),  # side by side, looking the same way
        ((0, 0, 0, 60), (0, -3, 180, 60), 0),  # back to back
        ((0, 0, 0, 60), (0, 20, 180, 60), 0),  # facing each other across a street
        ((0, 0, 0, 60), (0, 40, 180, 60), -1),  # across a square: too far for a negative
        ((0, 0, 0, 60), (25, 0, 0, 20), -1),  # parallel, narrow cones that never meet
        ((0, 0, 0, 60), (0, 0, 90, 60), -1),  # turned 90 degrees: neither
        ((0, 0, 0, 60), (50, 0, 0, 60), -1),  # too far apart for a positive
    ],
)
def test_what_the_rule_calls_a_pair(a, b, label) -> None:
    assert _verdict(a, b)[0] == label


def test_overlap_of_known_cones() -> None:
    one = np.zeros((1, 2))
    assert cone_overlap(one, [0], [60], one, [0], [60], 60)[0] == pytest.approx(1.0)
    assert cone_overlap(one, [0], [60], one, [30], [60], 60)[0] == pytest.approx(0.5, abs=0.02)
    assert cone_overlap(one, [0], [60], one, [0], [30], 60)[0] == pytest.approx(1.0, abs=0.02)
    assert cone_overlap(one, [0], [60], one, [180], [60], 60)[0] == 0.0


def test_the_tree_finds_what_all_pairs_would(tmp_path: Path) -> None:
    """The k-d tree search gives every pair the brute force over all pairs gives."""
    rng = np.random.default_rng(3)
    n = 300
    lat0, lon0 = 48.85, 2.35
    x, y = rng.uniform(-150, 150, n), rng.uniform(-150, 150, n)
    poses = pd.DataFrame(
        {
            "lat": lat0 + np.degrees(y / 6_371_008.8),
            "lon": lon0 + np.degrees(x / (6_371_008.8 * math.cos(math.radians(lat0)))),
            "heading": rng.uniform(0, 360, n),
            "fov": rng.uniform(40, 90, n),
        }
    )
    found = candidate_pairs(poses, RULE)
    from doppel_data.labels.poses import local_metres

    xy = local_metres(poses["lat"], poses["lon"])
    i, j = np.triu_indices(n, 1)
    h, f = poses["heading"].to_numpy(), poses["fov"].to_numpy()
    label, _ = verdict(xy[i], h[i], f[i], xy[j], h[j], f[j], RULE)
    expected = {(a, b, int(k)) for a, b, k in zip(i, j, label, strict=True) if k >= 0}
    got = set(zip(found["a"], found["b"], found["label"].astype(int), strict=True))
    assert got == expected and len(got) > 20


def test_frames_of_one_sequence_close_in_time_are_never_a_pair() -> None:
    poses = pd.DataFrame(
        {
            "lat": [48.85, 48.85001, 48.85002],
            "lon": [2.35, 2.35, 2.35],
            "heading": [0.0, 0.0, 0.0],
            "fov": [60.0, 60.0, 60.0],
            "sequence": ["s1", "s1", "s2"],
            "captured_at": [0.0, 1.0, 1.5],
        }
    )
    found = candidate_pairs(poses, RULE, min_gap=2.0)
    assert set(zip(found["a"], found["b"], strict=True)) == {(0, 2), (1, 2)}
    assert len(candidate_pairs(poses, RULE, min_gap=0.5)) == 3


# --- pose files ---------------------------------------------------------------------------

pose = st.fixed_dictionaries(
    {
        "lat": st.floats(-90, 90, allow_nan=False),
        "lon": st.floats(-180, 180, allow_nan=False),
        "heading": st.floats(0, 360, allow_nan=False),
        "fov": st.one_of(st.none(), st.floats(1, 360, allow_nan=False)),
        "captured_at": st.one_of(st.none(), st.integers(0, 2_000_000_000_000)),
        "sequence": st.one_of(st.none(), st.text("abcdef0123456789", min_size=1, max_size=8)),
    }
)
names = st.lists(st.from_regex(r"[A-Za-z0-9_]{1,12}", fullmatch=True), unique=True, max_size=8)


@settings(max_examples=60, deadline=None)
@given(
    names.flatmap(
        lambda ns: st.tuples(st.just(ns), st.lists(pose, min_size=len(ns), max_size=len(ns)))
    )
)
def test_pose_files_read_back_as_written(named) -> None:
    """The same poses through a CSV and through Mapillary-shaped records."""
    files, poses = named
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "poses.csv"
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["file", "lat", "lon", "heading", "fov", "captured_at", "sequence"])
            for name, p in zip(files, poses, strict=True):
                seconds = None if p["captured_at"] is None else p["captured_at"] / 1000
                cells = [p["fov"], seconds]
                fov, at = ("" if c is None else repr(c) for c in cells)
                coords = [repr(p[k]) for k in ("lat", "lon", "heading")]
                w.writerow([f"{name}.jpg", *coords, fov, at, p["sequence"] or ""])
        from_csv = pose_files.read(path)
        records = [
            {
                "id": name,
                "geometry": {"type": "Point", "coordinates": [p["lon"], p["lat"]]},
                "compass_angle": p["heading"],
                "captured_at": p["captured_at"],
                "sequence": p["sequence"],
            }
            for name, p in zip(files, poses, strict=True)
        ]
        path = Path(tmp) / "poses.json"
        path.write_text(json.dumps(records))
        from_json = pose_files.read(path)
        for name, p in zip(files, poses, strict=True):
            a, b = from_csv.find(f"sub/{name}.jpg"), from_json.find(f"{name}.jpg")
            assert a is not None and b is not None
            assert (a.lat, a.lon, a.heading) == (p["lat"], p["lon"], p["heading"])
            assert (b.lat, b.lon, b.heading) == (p["lat"], p["lon"], p["heading"])
            assert a.fov == p["fov"] and a.sequence == b.sequence == p["sequence"]
            if p["captured_at"] is None:
                assert a.captured_at is None and b.captured_at is None
            else:
                assert (
                    a.captured_at
                    == pytest.approx(b.captured_at)
                    == pytest.approx(p["captured_at"] / 1000)
                )


def test_mapillary_prefers_computed_values_and_reads_the_camera(tmp_path: Path) -> None:
    record = {
        "id": 4242,
        "geometry": {"type": "Point", "coordinates": [2.0, 48.0]},
        "computed_geometry": {"type": "Point", "coordinates": [2.1, 48.1]},
        "compass_angle": 10.0,
        "computed_compass_angle": 12.5,
        "captured_at": 1_600_000_000_000,
        "camera_type": "perspective",
        "camera_parameters": [0.8, -0.1, 0.01],
        "width": 4000,
        "height": 3000,
    }
    pano = {**record, "id": 4343, "camera_type": "spherical"}
    path = tmp_path / "records.json"
    path.write_text(json.dumps({"data": [record, pano]}))
    got = pose_files.read(path)
    p = got.find("4242.jpg")
    assert p is not None and (p.lat, p.lon, p.heading) == (48.1, 2.1, 12.5)
    assert p.fov == pytest.approx(math.degrees(2 * math.atan(0.5 / 0.8)))
    assert p.captured_at == 1_600_000_000 and p.source == "mapillary"
    assert got.find("x/4343.jpeg").fov == 360.0


BAD = {
    "missing column": ("file,lat,lon\na.jpg,1,2\n", "heading"),
    "latitude": ("file,lat,lon,heading\na.jpg,1,2,3\nb.jpg,91,2,3\n", ":3"),
    "heading": ("file,lat,lon,heading\na.jpg,1,2,361\n", "heading 361"),
    "not a number": ("file,lat,lon,heading\na.jpg,north,2,3\n", "'north'"),
    "duplicate": ("file,lat,lon,heading\na.jpg,1,2,3\na.jpg,1,2,4\n", "twice"),
    "time": ("file,lat,lon,heading,captured_at\na.jpg,1,2,3,yesterday\n", "yesterday"),
    "no geometry": (json.dumps([{"id": "7", "compass_angle": 3}]), "record 0 (id 7)"),
    "duplicate id": (json.dumps([{"id": 7, "geometry": {"coordinates": [1, 2]}}] * 2), "twice"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_pose_files_are_one_line(case: str, tmp_path: Path) -> None:
    text, word = BAD[case]
    path = tmp_path / ("p.json" if text.startswith("[") else "p.csv")
    path.write_text(text)
    with pytest.raises(UsageError, match=word.replace("(", r"\(").replace(")", r"\)")):
        pose_files.read(path)
