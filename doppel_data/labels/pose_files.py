"""Camera poses from a file: a CSV written by hand or by a script, or Mapillary's image records.

- **CSV**: a header with ``file``, ``lat``, ``lon``, ``heading`` and optionally ``fov``,
  ``altitude``, ``captured_at`` (ISO 8601, or seconds since 1970) and ``sequence``; one row
  per photo, named by its path under the import root or its file name. An empty cell is
  unknown.
- **Mapillary**: a JSON list of API v4 image records (or the API's ``{"data": [...]}``), each
  with ``id``, ``computed_geometry`` else ``geometry`` (GeoJSON ``[lon, lat]``),
  ``computed_compass_angle`` else ``compass_angle``, ``captured_at`` (milliseconds),
  ``sequence``, ``camera_type``, ``camera_parameters`` and ``width``/``height``. A photo is
  matched by its file name's stem, the record's id. The field of view comes from the camera:
  360 degrees for a spherical one; for a perspective or fisheye one the first parameter is
  the focal length over the image's larger side (OpenSfM's convention, which Mapillary's
  reconstructions use).

Every value is checked; a bad one is one line naming the row (or record) and the value
(:class:`~doppel_data.errors.UsageError`, exit 2), before anything is written.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath
from typing import Any

from doppel_data.errors import UsageError

REQUIRED = ("file", "lat", "lon", "heading")
OPTIONAL = ("fov", "altitude", "captured_at", "sequence")


@dataclass(frozen=True, kw_only=True)
class Pose:
    """Where a camera stood, where it looked and how wide; None is unknown."""

    lat: float | None = None
    lon: float | None = None
    heading: float | None = None
    fov: float | None = None
    altitude: float | None = None
    captured_at: float | None = None  # seconds since 1970, UTC
    sequence: str | None = None
    source: str = "csv"  # csv | mapillary | exif

    @property
    def placed(self) -> bool:
        return self.lat is not None and self.lon is not None and self.heading is not None


@dataclass
class PoseFile:
    """The poses of a file by the names a photo is matched with."""

    path: Path
    by_name: dict[str, Pose]

    def find(self, rel: str) -> Pose | None:
        """The pose of the photo at ``rel`` (a path under the import root): by that path, by
        its file name, or by its stem (a Mapillary id)."""
        p = PurePosixPath(rel)
        for key in (rel, p.name, p.stem):
            if key in self.by_name:
                return self.by_name[key]
        return None


def read(path: Path) -> PoseFile:
    """A CSV or Mapillary JSON pose file (by its content: JSON starts with ``[`` or ``{``)."""
    if not path.is_file():
        raise UsageError(f"--poses {path}: no such file (a CSV, a Mapillary JSON, or exif)")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise UsageError(f"--poses {path}: not UTF-8 text ({e.reason})") from None
    if text.lstrip()[:1] in ("[", "{"):
        return PoseFile(path, _mapillary(path, text))
    return PoseFile(path, _csv(path, text))


def _number(value: str | None, where: str, name: str, lo: float, hi: float) -> float | None:
    if value is None or str(value).strip() == "":
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{where}: {name} {value!r} is not a number") from None
    if not (math.isfinite(x) and lo <= x <= hi):
        raise UsageError(f"{where}: {name} {value} is outside {lo:g} to {hi:g}")
    return x


def _time(value: Any, where: str, per_second: float = 1.0) -> float | None:
    """Seconds since 1970 from a number (in 1/``per_second`` s) or ISO 8601 text."""
    if value is None or str(value).strip() == "":
        return None
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value) / per_second
    text = str(value).strip()
    try:
        return float(text) / per_second
    except ValueError:
        pass
    try:
        moment = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise UsageError(
            f"{where}: captured_at {text!r} is neither ISO 8601 nor seconds since 1970"
        ) from None
    if moment.tzinfo is None:
        moment = moment.replace(tzinfo=UTC)
    return moment.timestamp()


def _pose(raw: dict[str, Any], where: str, source: str) -> Pose:
    sequence = raw.get("sequence")
    return Pose(
        lat=_number(raw.get("lat"), where, "latitude", -90, 90),
        lon=_number(raw.get("lon"), where, "longitude", -180, 180),
        heading=_number(raw.get("heading"), where, "heading", 0, 360),
        fov=_fov(raw.get("fov"), where),
        altitude=_number(raw.get("altitude"), where, "altitude", -1e4, 1e5),
        captured_at=_time(raw.get("captured_at"), where, raw.get("per_second", 1.0)),
        sequence=str(sequence).strip() or None if sequence not in (None, "") else None,
        source=source,
    )


def _fov(value: Any, where: str) -> float | None:
    fov = _number(value, where, "fov", 0, 360)
    if fov == 0:
        raise UsageError(f"{where}: fov 0 sees nothing; give degrees above 0")
    return fov


def _csv(path: Path, text: str) -> dict[str, Pose]:
    try:
        reader = csv.DictReader(text.splitlines())
        header = [h.strip() for h in reader.fieldnames or []]
        rows = [(reader.line_num, r) for r in reader]
    except csv.Error as e:
        raise UsageError(f"--poses {path}: not a CSV file ({e})") from None
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise UsageError(
            f"--poses {path}:1: no column {', '.join(missing)} (needs {', '.join(REQUIRED)}; "
            f"may have {', '.join(OPTIONAL)})"
        )
    out: dict[str, Pose] = {}
    seen: dict[str, int] = {}
    for line, raw in rows:
        row = {(k or "").strip(): (v or "").strip() for k, v in raw.items() if k is not None}
        where = f"--poses {path}:{line}"
        name = row["file"]
        if not name:
            raise UsageError(f"{where}: no file name")
        if name in seen:
            raise UsageError(f"{where}: file {name!r} is listed twice (also on line {seen[name]})")
        seen[name] = line
        out[name] = _pose(row, where, "csv")
    return out


def _mapillary(path: Path, text: str) -> dict[str, Pose]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise UsageError(f"--poses {path}: not JSON ({e})") from None
    if isinstance(data, dict) and isinstance(data.get("data"), list):
        data = data["data"]  # the API's own envelope
    if not isinstance(data, list):
        kind = type(data).__name__
        raise UsageError(f"--poses {path}: a JSON list of Mapillary image records, got {kind}")
    out: dict[str, Pose] = {}
    for k, record in enumerate(data):
        where = f"--poses {path}: record {k}"
        if not isinstance(record, dict) or record.get("id") in (None, ""):
            raise UsageError(f"{where}: not an image record with an id")
        key = str(record["id"])
        where += f" (id {key})"
        if key in out:
            raise UsageError(f"{where}: the id is listed twice")
        out[key] = _record(record, where)
    return out


def _record(record: dict[str, Any], where: str) -> Pose:
    geometry = record.get("computed_geometry") or record.get("geometry")
    coords = geometry.get("coordinates") if isinstance(geometry, dict) else None
    if not (isinstance(coords, list) and len(coords) >= 2):
        raise UsageError(f"{where}: no geometry (computed_geometry or geometry, [lon, lat])")
    angle = record.get("computed_compass_angle")
    if angle is None:
        angle = record.get("compass_angle")
    altitude = record.get("computed_altitude", record.get("altitude"))
    raw = {
        "lat": coords[1],
        "lon": coords[0],
        "heading": angle,
        "fov": mapillary_fov(record),
        "altitude": altitude,
        "captured_at": record.get("captured_at"),
        "per_second": 1000.0,
        "sequence": record.get("sequence"),
    }
    return _pose(raw, where, "mapillary")


def mapillary_fov(record: dict[str, Any]) -> float | None:
    """The horizontal field of view of a Mapillary camera, when its record says."""
    kind = str(record.get("camera_type") or "").lower()
    if kind in ("spherical", "equirectangular"):
        return 360.0
    params = record.get("camera_parameters")
    width, height = record.get("width"), record.get("height")
    if not (isinstance(params, list) and params):
        return None
    if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
        return None
    focal = params[0]
    if not isinstance(focal, int | float) or focal <= 0:
        return None
    half = width / (2.0 * focal * max(width, height))
    return math.degrees(2 * math.atan(half))
