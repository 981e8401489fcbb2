"""The geometry labeller: bearings on the sphere against geographiclib, the sector rule and
its dead zones, and EXIF GPS blocks as phones (and broken files) write them."""

from __future__ import annotations

import io
import math

import numpy as np
import piexif
import pytest
from geographiclib.geodesic import Geodesic
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from doppel_data.labels import exif, geo

LANDMARK = (48.8738, 2.2950)  # the Arc de Triomphe
RULE = geo.GeoRule()


def offset(lat: float, lon: float, bearing: float, metres: float) -> tuple[float, float]:
    """The point ``metres`` away from (lat, lon) along ``bearing``, on the WGS84 ellipsoid."""
    g = Geodesic.WGS84.Direct(lat, lon, bearing, metres)
    return g["lat2"], g["lon2"]


@settings(max_examples=200, deadline=None)
@given(
    lat=st.floats(-80, 80),
    lon=st.floats(-179, 179),
    bearing=st.floats(0, 359.99),
    metres=st.floats(5, 5000),
)
def test_haversine_agrees_with_geographiclib(
    lat: float, lon: float, bearing: float, metres: float
) -> None:
    lat2, lon2 = offset(lat, lon, bearing, metres)
    distance, got = geo.distance_bearing(lat, lon, lat2, lon2)
    assert distance == pytest.approx(metres, rel=0.006)  # sphere vs ellipsoid
    assert geo.angle_between(got, bearing) < 0.5


@settings(max_examples=200, deadline=None)
@given(bearing=st.floats(0, 359.99), metres=st.floats(20, 900), oblique=st.floats(0, 40))
def test_side_is_the_sector_of_the_bearing_outside_the_dead_zone(
    bearing: float, metres: float, oblique: float
) -> None:
    camera = offset(*LANDMARK, bearing, metres)
    got = geo.label(LANDMARK, camera, None, geo.GeoRule(oblique=oblique))
    to_border = min(geo.angle_between(bearing, b) for b in (45, 135, 225, 315))
    if to_border < oblique - 0.5:
        assert got.direction is None and got.reason == "oblique"
    elif to_border > oblique + 0.5:
        want = geo.SECTORS[int(((bearing + 45) % 360) // 90)]
        assert got.direction == want and got.reason is None


@pytest.mark.parametrize(
    ("bearing", "metres", "heading", "direction", "reason"),
    [
        (0, 200, 180, "north", None),
        (90, 200, None, "east", None),
        (180, 200, 0, "south", None),
        (270, 200, 100, "west", None),
        (45, 200, None, None, "oblique"),
        (0, 5000, None, None, "too far"),
        (0, 3, None, None, "too close"),
        (0, 200, 0, None, "looks away"),
        (0, 200, 250, None, "looks away"),
        (0, 200, 400, None, "heading 400 outside 0-360"),
    ],
)
def test_rule_cases(
    bearing: float, metres: float, heading: float | None, direction: str | None, reason: str | None
) -> None:
    got = geo.label(LANDMARK, offset(*LANDMARK, bearing, metres), heading, RULE)
    assert (got.direction, got.reason) == (direction, reason)


def test_no_or_bad_position_is_a_reason() -> None:
    for camera in ((None, None), (91.0, 0.0), (0.0, 181.0), (math.nan, 0.0)):
        assert geo.label(LANDMARK, camera, None, RULE).reason == "no position"


def _dms(value: float) -> tuple[tuple[int, int], ...]:
    value = abs(value)
    d = int(value)
    m = int((value - d) * 60)
    s = round(((value - d) * 60 - m) * 60 * 1000)
    return ((d, 1), (m, 1), (s, 1000))


def jpeg_with_gps(gps: dict) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(buf, "JPEG", exif=piexif.dump({"GPS": gps}))
    return buf.getvalue()


def test_exif_gps_as_a_phone_writes_it() -> None:
    lat, lon = -33.85678, 151.21530  # south and east of zero: the references matter
    data = jpeg_with_gps(
        {
            piexif.GPSIFD.GPSLatitudeRef: b"S",
            piexif.GPSIFD.GPSLatitude: _dms(lat),
            piexif.GPSIFD.GPSLongitudeRef: b"E",
            piexif.GPSIFD.GPSLongitude: _dms(lon),
            piexif.GPSIFD.GPSImgDirectionRef: b"T",
            piexif.GPSIFD.GPSImgDirection: (2705, 10),
        }
    )
    got = exif.from_image_bytes(data)
    assert got.lat == pytest.approx(lat, abs=1e-6) and got.lon == pytest.approx(lon, abs=1e-6)
    assert got.heading == pytest.approx(270.5) and got.reason is None


@pytest.mark.parametrize(
    ("gps", "says"),
    [
        (
            {
                piexif.GPSIFD.GPSLatitudeRef: b"X",
                piexif.GPSIFD.GPSLatitude: ((1, 1), (0, 1), (0, 1)),
                piexif.GPSIFD.GPSLongitudeRef: b"E",
                piexif.GPSIFD.GPSLongitude: ((1, 1), (0, 1), (0, 1)),
            },
            "neither N nor S",
        ),
        (
            {
                piexif.GPSIFD.GPSLatitudeRef: b"N",
                piexif.GPSIFD.GPSLatitude: ((1, 0), (0, 1), (0, 1)),
                piexif.GPSIFD.GPSLongitudeRef: b"E",
                piexif.GPSIFD.GPSLongitude: ((1, 1), (0, 1), (0, 1)),
            },
            "malformed",
        ),
        (
            {
                piexif.GPSIFD.GPSLatitudeRef: b"N",
                piexif.GPSIFD.GPSLatitude: ((95, 1), (0, 1), (0, 1)),
                piexif.GPSIFD.GPSLongitudeRef: b"E",
                piexif.GPSIFD.GPSLongitude: ((1, 1), (0, 1), (0, 1)),
            },
            "out of range",
        ),
        ({}, "no position"),
    ],
)
def test_malformed_exif_gives_a_reason(gps: dict, says: str) -> None:
    got = exif.from_image_bytes(jpeg_with_gps(gps))
    assert got.lat is None and got.reason is not None and says in got.reason


def test_heading_out_of_range_is_dropped_not_the_position() -> None:
    data = jpeg_with_gps(
        {
            piexif.GPSIFD.GPSLatitudeRef: b"N",
            piexif.GPSIFD.GPSLatitude: _dms(10.0),
            piexif.GPSIFD.GPSLongitudeRef: b"W",
            piexif.GPSIFD.GPSLongitude: _dms(20.0),
            piexif.GPSIFD.GPSImgDirection: (7200, 10),
        }
    )
    got = exif.from_image_bytes(data)
    assert got.lon == pytest.approx(-20.0, abs=1e-6) and got.heading is None
