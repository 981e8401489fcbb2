"""Where a camera stood and looked, from a photo's EXIF GPS block.

Every phone writes ``GPSLatitude``/``GPSLongitude`` (degrees, minutes, seconds as rationals,
with an N/S and E/W reference letter) and most write ``GPSImgDirection`` (degrees from true or
magnetic north). Anything malformed gives no position and a reason, never an exception.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

GPS_IFD = 0x8825
EXIF_IFD = 0x8769
FOCAL_LENGTH, FOCAL_35MM, PLANE_X_RES, PLANE_UNIT = 0x920A, 0xA405, 0xA20E, 0xA210
PLANE_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}  # inch, cm, mm, µm
LAT_REF, LAT, LON_REF, LON, DIR_REF, DIR = 1, 2, 3, 4, 16, 17


@dataclass(frozen=True, kw_only=True)
class CameraPosition:
    lat: float | None = None
    lon: float | None = None
    heading: float | None = None
    reason: str | None = None  # why there is no position, when there is none


def _number(value: Any) -> float:
    """One EXIF rational (Pillow's IFDRational, a (num, den) pair, or a plain number)."""
    if isinstance(value, tuple | list) and len(value) == 2:
        num, den = value
        value = float(num) / float(den)
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"rational {value!r} is not a number")
    return out


def _degrees(parts: Any, ref: Any, positive: str, negative: str) -> float:
    if isinstance(ref, bytes):
        ref = ref.decode("ascii", "replace")
    ref = str(ref).strip("\x00 ").upper()
    if ref not in (positive, negative):
        raise ValueError(f"GPS reference {ref!r} is neither {positive} nor {negative}")
    if not isinstance(parts, Sequence) or isinstance(parts, str | bytes) or not parts:
        raise ValueError(f"GPS coordinate {parts!r} is not degrees, minutes, seconds")
    values = [_number(p) for p in parts][:3]
    d = (
        values[0]
        + (values[1] / 60 if len(values) > 1 else 0)
        + (values[2] / 3600 if len(values) > 2 else 0)
    )
    return -d if ref == negative else d


_BAD = (ValueError, TypeError, ZeroDivisionError, OverflowError)


def _checked(read_lat_lon: Any, read_heading: Any) -> CameraPosition:
    """The position two readers give, or why there is none; a heading out of 0-360 or
    unreadable is dropped, not the position."""
    try:
        lat, lon = read_lat_lon()
    except _BAD as e:
        return CameraPosition(reason=f"malformed EXIF GPS: {e}")
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        return CameraPosition(reason=f"position {lat:.6f}, {lon:.6f} out of range")
    try:
        heading = read_heading()
    except _BAD:
        heading = None
    if heading is not None and not 0 <= heading <= 360:
        heading = None
    return CameraPosition(lat=lat, lon=lon, heading=heading)


def from_gps_ifd(gps: Mapping[int, Any]) -> CameraPosition:
    """The position and heading in a GPS IFD (tag number -> value)."""
    if LAT not in gps or LON not in gps:
        return CameraPosition(reason="no position")
    return _checked(
        lambda: (
            _degrees(gps[LAT], gps.get(LAT_REF, ""), "N", "S"),
            _degrees(gps[LON], gps.get(LON_REF, ""), "E", "W"),
        ),
        lambda: _number(gps[DIR]) if DIR in gps else None,
    )


def from_image_bytes(data: bytes) -> CameraPosition:
    """The GPS block of an image file's EXIF, read with Pillow."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as im:
            gps = dict(im.getexif().get_ifd(GPS_IFD))
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError) as e:
        return CameraPosition(reason=f"EXIF unreadable: {e}")
    return from_gps_ifd(gps)


@dataclass(frozen=True, kw_only=True)
class Lens:
    """What EXIF says of the lens and sensor, for the field of view."""

    focal_35mm: float | None = None
    focal_mm: float | None = None
    sensor_width_mm: float | None = None


def lens_of(data: bytes) -> Lens:
    """The 35 mm-equivalent focal length, the focal length and the sensor's width (from the
    focal plane's resolution and the image's width) of an image file; unknowns are None."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as im:
            ifd = dict(im.getexif().get_ifd(EXIF_IFD))
            width = im.size[0]
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError):
        return Lens()

    def value(tag: int) -> float | None:
        try:
            v = _number(ifd[tag]) if tag in ifd else None
        except _BAD:
            return None
        return v if v and v > 0 else None

    sensor = None
    xres, unit = value(PLANE_X_RES), ifd.get(PLANE_UNIT, 2)
    if xres and unit in PLANE_UNIT_MM:
        sensor = width / xres * PLANE_UNIT_MM[unit]
    return Lens(focal_35mm=value(FOCAL_35MM), focal_mm=value(FOCAL_LENGTH), sensor_width_mm=sensor)


def _rational(value: float, scale: int) -> Any:
    from PIL.TiffImagePlugin import IFDRational

    return IFDRational(round(value * scale), scale)


def gps_exif(
    lat: float, lon: float, heading: float | None, focal_35mm: float | None = None
) -> bytes:
    """An EXIF block with a GPS IFD as a phone writes it (degrees, minutes, seconds), and the
    35 mm-equivalent focal length when given."""
    from PIL import Image

    def dms(value: float) -> tuple[Any, Any, Any]:
        value = abs(value)
        d, rest = int(value), (value - int(value)) * 60
        m = int(rest)
        return _rational(d, 1), _rational(m, 1), _rational((rest - m) * 60, 10_000)

    block = Image.Exif()
    gps = block.get_ifd(GPS_IFD)
    gps.update(
        {
            LAT_REF: "N" if lat >= 0 else "S",
            LAT: dms(lat),
            LON_REF: "E" if lon >= 0 else "W",
            LON: dms(lon),
        }
    )
    if heading is not None:
        gps.update({DIR_REF: "T", DIR: _rational(heading % 360.0, 100)})
    if focal_35mm is not None:
        block.get_ifd(EXIF_IFD)[FOCAL_35MM] = round(focal_35mm)
    return bytes(block.tobytes())


def camera_columns(position: CameraPosition) -> dict[str, Any]:
    """The images.parquet columns of a position read from EXIF."""
    found = position.lat is not None
    return {
        "camera_lat": position.lat,
        "camera_lon": position.lon,
        "camera_heading": position.heading,
        "geo_source": "exif" if found else None,
        "geo_reason": None if found else position.reason,
    }


def _mediawiki_number(value: Any) -> float:
    """A metadata value as MediaWiki gives it: a number, or a rational as text ("541/2")."""
    if isinstance(value, str) and "/" in value:
        num, _, den = value.partition("/")
        return _number((float(num), float(den)))
    return _number(value)


def from_mediawiki(metadata: list[dict[str, Any]] | None) -> CameraPosition:
    """The position in ``imageinfo``'s ``commonmetadata``: MediaWiki has already turned
    ``GPSLatitude`` and its reference letter into signed decimal degrees."""
    fields = {m.get("name"): m.get("value") for m in metadata or [] if isinstance(m, dict)}
    if "GPSLatitude" not in fields or "GPSLongitude" not in fields:
        return CameraPosition(reason="no position")
    return _checked(
        lambda: (
            _mediawiki_number(fields["GPSLatitude"]),
            _mediawiki_number(fields["GPSLongitude"]),
        ),
        lambda: (
            _mediawiki_number(fields["GPSImgDirection"]) if "GPSImgDirection" in fields else None
        ),
    )
