"""The COLMAP model reader (``colmap/models.py``): property tests against the binary format as
pycolmap reads it, and any file cut short or spoiled refused as one ModelError."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from doppel_data.colmap.models import ModelError, overlaps, read_tracks
from tests.colmap_models import write_model

NAMES = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\0/"), min_size=1)


@st.composite
def models(draw: st.DrawFn) -> tuple[list[str], list[list[int]], list[int]]:
    n = draw(st.integers(1, 6))
    names = draw(st.lists(NAMES, min_size=n, max_size=n, unique=True))
    ids = draw(st.lists(st.integers(1, 2**32 - 2), min_size=n, max_size=n, unique=True))
    track = st.lists(st.integers(0, n - 1), min_size=1, max_size=4)
    tracks = draw(st.lists(track, max_size=12))
    return names, tracks, ids


@settings(max_examples=60, deadline=None)
@given(models())
def test_tracks_read_back_as_pycolmap_reads_them(model) -> None:
    """Whatever the names (any Unicode), ids and tracks (repeats of an image included): the
    same images, and the same points, each seen by the same images, as pycolmap reads."""
    names, tracks, ids = model
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_model(folder, names, [np.asarray(t) for t in tracks], image_ids=ids)
        got = read_tracks(folder)
        rec = pycolmap.Reconstruction(folder)
        assert sorted(got.names) == sorted(i.name for i in rec.images.values())
        ours: dict[int, list[str]] = {}
        for row, point in zip(got.image_rows, got.points, strict=True):
            ours.setdefault(int(point), []).append(got.names[row])
        theirs = [
            sorted(rec.images[el.image_id].name for el in p.track.elements)
            for p in rec.points3D.values()
        ]
        assert sorted(sorted(v) for v in ours.values()) == sorted(theirs)
        ov = overlaps(got)
        assert ov["overlap"].between(0, 1).all() and (ov["shared"] > 0).all()


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("model")
    tracks = [np.array(t) for t in ([0, 1], [1, 2], [0, 1, 2], [2])]
    write_model(folder, ["a.jpg", "b b.jpg", "ç.jpg"], tracks)
    return folder


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(["images.bin", "points3D.bin"]), st.floats(0, 1, exclude_max=True))
def test_a_file_cut_anywhere_is_one_error(small: Path, file: str, where: float) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for f in small.iterdir():
            (folder / f.name).write_bytes(f.read_bytes())
        data = (small / file).read_bytes()
        (folder / file).write_bytes(data[: int(where * len(data))])
        with pytest.raises(ModelError, match=file):
            read_tracks(folder)


@pytest.mark.parametrize(
    ("file", "data", "word"),
    [
        ("images.bin", b"<html>Access denied</html>", "entries"),
        ("points3D.bin", b"\x01" + b"\x00" * 7 + b"\xff" * 60, "cut short"),
        ("cameras.bin", None, "cameras.bin"),
    ],
)
def test_not_a_model_is_one_error(small: Path, tmp_path: Path, file, data, word) -> None:
    for f in small.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    if data is None:
        (tmp_path / file).unlink()
    else:
        (tmp_path / file).write_bytes(data)
    with pytest.raises(ModelError, match=word):
        read_tracks(tmp_path)


def test_a_track_of_an_image_the_model_lacks(small: Path, tmp_path: Path) -> None:
    write_model(tmp_path, ["a.jpg", "b.jpg"], [np.array([0, 1])], image_ids=[1, 2])
    other = tmp_path / "other"
    write_model(other, ["a.jpg", "b.jpg"], [np.array([0, 1])], image_ids=[1, 7])
    (tmp_path / "images.bin").write_bytes((small / "images.bin").read_bytes())
    (tmp_path / "points3D.bin").write_bytes((other / "points3D.bin").read_bytes())
    with pytest.raises(ModelError, match=r"images\.bin lacks"):
        read_tracks(tmp_path)
