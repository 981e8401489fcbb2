"""Which side of a landmark a photo shows, from where the camera stood and where it looked.

The side is the compass sector of the bearing from the landmark to the camera: a camera north
of the building sees its north facade. Near a sector border (a corner of the building) the
side is ambiguous, so a dead zone of ``oblique`` degrees on each side of every border gives no
label; so do cameras too far (a skyline shot), too close (GPS error swamps the bearing), or
looking away from the landmark. A library: crawl and import-folder use it, it imports no
stage.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

from doppel_data.config import option
from doppel_data.errors import UsageError

log = logging.getLogger(__name__)

EARTH_RADIUS_M = 6_371_008.8  # the mean radius (IUGG): haversine's error is below 0.5 %
SECTORS = ("north", "east", "south", "west")
ON_CONFLICT = ("skip", "category", "geometry")


@dataclass(frozen=True, kw_only=True)
class GeoRule:
    """The labeller's thresholds (each a `--geo-*` option of crawl and import-folder)."""

    oblique: float = 15.0  # degrees of dead zone on each side of a sector border
    min_m: float = 10.0  # closer than this: no label (GPS error is about 5-10 m)
    max_m: float = 1000.0  # farther than this: no label
    max_look: float = 60.0  # heading more than this away from the landmark: no label


@dataclass(kw_only=True)
class GeoConfig:
    """Geometry as a second labeller: import-folder, synth and crawl share these options."""

    lat: float | None = option(
        None,
        min=-90,
        max=90,
        help="The landmark's latitude (degrees); with --lon, photos are "
        "also labelled by where they were taken (docs/labels.md).",
    )
    lon: float | None = option(None, min=-180, max=180, help="The landmark's longitude.")
    geo_oblique: float = option(
        GeoRule.oblique,
        min=0,
        max=45,
        help="No geometry label within this many degrees of a "
        "sector border (a corner of the building).",
    )
    geo_min_m: float = option(
        GeoRule.min_m, min=0, help="No geometry label closer than this to the landmark (GPS error)."
    )
    geo_max_m: float = option(GeoRule.max_m, min=0, help="No geometry label farther than this.")
    geo_max_look: float = option(
        GeoRule.max_look,
        min=0,
        max=180,
        help="No geometry label when the camera's heading "
        "points more than this away from the landmark.",
    )
    on_conflict: str = option(
        "skip",
        choices=ON_CONFLICT,
        help="Category and geometry disagree: no label (skip, "
        "until a review settles it), or trust the category or the geometry.",
    )

    def check(self) -> None:
        if (self.lat is None) != (self.lon is None):
            given = "--lat" if self.lat is not None else "--lon"
            raise UsageError(
                f"{given} without {'--lon' if given == '--lat' else '--lat'}: "
                "give the landmark's position as both"
            )

    def landmark(self) -> tuple[float, float] | None:
        return None if self.lat is None or self.lon is None else (self.lat, self.lon)

    def rule(self) -> GeoRule:
        return GeoRule(
            oblique=self.geo_oblique,
            min_m=self.geo_min_m,
            max_m=self.geo_max_m,
            max_look=self.geo_max_look,
        )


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


def destination(lat: float, lon: float, bearing: float, metres: float) -> tuple[float, float]:
    """The point ``metres`` from (lat, lon) along ``bearing``, on the sphere."""
    p1, l1, b = math.radians(lat), math.radians(lon), math.radians(bearing)
    d = metres / EARTH_RADIUS_M
    p2 = math.asin(math.sin(p1) * math.cos(d) + math.cos(p1) * math.sin(d) * math.cos(b))
    l2 = l1 + math.atan2(
        math.sin(b) * math.sin(d) * math.cos(p1), math.cos(d) - math.sin(p1) * math.sin(p2)
    )
    return math.degrees(p2), (math.degrees(l2) + 540.0) % 360.0 - 180.0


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


def combine(
    category: str | None, geometry: str | None, on_conflict: str = "skip"
) -> tuple[str | None, str | None]:
    """(direction, label_source) from a category's label and geometry's. Geometry judges
    only compass sides: a category label such as front or north-east stands alone."""
    if category and category not in SECTORS:
        return category, "category"
    if category and geometry:
        if category == geometry:
            return category, "both"
        chosen = {"skip": None, "category": category, "geometry": geometry}[on_conflict]
        return chosen, "conflict"
    if category:
        return category, "category"
    if geometry:
        return geometry, "geometry"
    return None, None


def label_rows(rows: list[dict[str, Any]], config: GeoConfig) -> Counter[str]:
    """Give each row (an images.parquet row with ``camera_*`` filled, its category's label in
    ``direction``) its geometry label and the combined ``direction`` and ``label_source``.
    Geometry alone labels a photo only where the scene's category labels are compass sides
    (or there are none): a "north" beside "front" and "back" would pair the same side as two.
    Returns counts by label_source, and by reason of the photos geometry left unlabelled."""
    counts: Counter[str] = Counter()
    landmark = config.landmark()
    cats = {r["direction"] for r in rows if r.get("direction")}
    compass = cats <= set(SECTORS)
    for row in rows:
        category = row.get("direction") or None
        geometry = None
        if landmark is not None and row.get("status") != "failed":
            g = label(
                landmark,
                (row.get("camera_lat"), row.get("camera_lon")),
                row.get("camera_heading"),
                config.rule(),
            )
            row["geo_direction"], row["geo_reason"] = g.direction, g.reason
            if g.direction and not compass:
                row["geo_reason"] = "the scene's category labels are not compass sides"
            geometry = g.direction if compass else None
            if g.direction is None:
                counts[f"unlabelled: {row['geo_reason']}"] += 1
            if geometry and not category:
                row["direction_rule"] = (
                    f"geometry: bearing {g.bearing:.0f} deg at {g.distance_m:.0f} m"
                )
        direction, source = combine(category, geometry, config.on_conflict)
        if source == "conflict":
            row["direction_rule"] = (
                f"conflict: category {category} ({row.get('direction_rule')})"
                f", geometry {geometry}; --on-conflict "
                f"{config.on_conflict}"
            )
        row["direction"], row["label_source"] = direction, source
        counts[source or "unlabelled"] += 1
    return counts


def log_labels(counts: Counter[str], config: GeoConfig) -> None:
    """One line: the labels by source, or that geometry is off for want of a position."""
    if config.landmark() is None:
        log.info("geometry off: the landmark has no position (--lat and --lon)")
        return
    log.info("labels by source: %s", ", ".join(f"{k} {v:,}" for k, v in sorted(counts.items())))
