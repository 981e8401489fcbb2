"""Which side of a landmark a photo shows, from where the camera stood and where it looked.

The side is the compass sector of the bearing from the landmark to the camera: a camera north
of the building sees its north facade. Near a sector border (a corner of the building) the
side is ambiguous, so a dead zone of ``oblique`` degrees on each side of every border gives no
label; so do cameras too far (a skyline shot), too close (GPS error swamps the bearing), or
looking away from the landmark. A library: crawl and import-folder use it, it imports no
stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_371_008.8  # the mean radius (IUGG): haversine's error is below 0.5 %
SECTORS = ("north", "east", "south", "west")


@dataclass(frozen=True, kw_only=True)
class GeoRule:
    """The labeller's thresholds (each a `--geo-*` option of crawl and import-folder)."""

    oblique: float = 15.0  # degrees of dead zone on each side of a sector border
    min_m: float = 10.0  # closer than this: no label (GPS error is about 5-10 m)
    max_m: float = 1000.0  # farther than this: no label
    max_look: float = 60.0  # heading more than this away from the landmark: no label


@dataclass(frozen=True, kw_only=True)
class GeoLabel:
    """The side geometry gives (or None and why), with the figures it was read from."""

    direction: str | None
    reason: str | None
    distance_m: float | None = None
    bearing: float | None = None  # from the landmark to the camera, degrees from north


def valid_position(lat: float | None, lon: float | None) -> bool:
    return (
        lat is not None
        and lon is not None
        and math.isfinite(lat)
        and math.isfinite(lon)
        and -90 <= lat <= 90
        and -180 <= lon <= 180
    )


def distance_bearing(lat1: float, lon1: float, lat2: float, lon2: float) -> tuple[float, float]:
    """Great-circle distance in metres (haversine) and the initial bearing from point 1 to
    point 2, in degrees from north, clockwise, in [0, 360)."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    distance = 2 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(h)))
    y = math.sin(dl) * math.cos(p2)
    x = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    return distance, math.degrees(math.atan2(y, x)) % 360.0


def angle_between(a: float, b: float) -> float:
    """The smaller angle between two compass directions, in [0, 180]."""
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def sector(bearing: float, oblique: float) -> str | None:
    """north, east, south or west; None within ``oblique`` degrees of a border (45, 135, ...)."""
    b = bearing % 360.0
    to_border = min(angle_between(b, border) for border in (45.0, 135.0, 225.0, 315.0))
    if to_border < oblique:
        return None
    return SECTORS[int(((b + 45.0) % 360.0) // 90.0)]


def label(
    landmark: tuple[float, float],
    camera: tuple[float | None, float | None],
    heading: float | None,
    rule: GeoRule,
) -> GeoLabel:
    """The side a photo taken at ``camera`` (looking along ``heading``, if known) shows."""
    lat, lon = camera
    if not valid_position(lat, lon):
        return GeoLabel(direction=None, reason="no position")
    assert lat is not None and lon is not None
    if heading is not None and not (math.isfinite(heading) and 0 <= heading <= 360):
        return GeoLabel(direction=None, reason=f"heading {heading} outside 0-360")
    distance, bearing = distance_bearing(landmark[0], landmark[1], lat, lon)
    figures = {"distance_m": round(distance, 1), "bearing": round(bearing, 1)}
    if distance > rule.max_m:
        return GeoLabel(direction=None, reason="too far", **figures)
    if distance < rule.min_m:
        return GeoLabel(direction=None, reason="too close", **figures)
    if heading is not None and angle_between(heading, (bearing + 180.0) % 360.0) > rule.max_look:
        return GeoLabel(direction=None, reason="looks away", **figures)
    side = sector(bearing, rule.oblique)
    if side is None:
        return GeoLabel(direction=None, reason="oblique", **figures)
    return GeoLabel(direction=side, reason=None, **figures)
