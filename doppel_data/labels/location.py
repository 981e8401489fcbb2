"""Positions in Commons wikitext: where a camera stood (``{{Location}}``, ``{{Camera
location}}``) and where the object is (``{{Object location}}`` on a category page).

Both take decimal degrees (``{{Location|48.87|2.29|heading:SE}}``) or degrees, minutes and
seconds with hemisphere letters (``{{Location|48|52|26|N|2|17|42|E}}``); attributes such as
``heading:90`` sit in a positional parameter, joined by ``_`` with others. A template that
can't be read gives None, never an exception.
"""

from __future__ import annotations

import re

CAMERA = ("location", "location dec", "camera location", "camera location dec")
OBJECT = ("object location", "object location dec")
_TEMPLATE = re.compile(r"\{\{\s*([^|{}]+?)\s*\|([^{}]*)\}\}")
_WINDS = ("N NNE NE ENE E ESE SE SSE S SSW SW WSW W WNW NW NNW").split()


def _coordinates(params: list[str]) -> tuple[float, float, list[str]] | None:
    """(lat, lon, the other parameters) of a template's positional parameters."""
    hemis = [i for i, p in enumerate(params) if p.upper() in ("N", "S", "E", "W")]
    try:
        if len(hemis) >= 2 and hemis[0] >= 1:
            (i, j) = hemis[:2]
            lat = _dms(params[:i], params[i])
            lon = _dms(params[i + 1 : j], params[j])
            rest = params[j + 1 :]
        else:
            lat, lon, rest = float(params[0]), float(params[1]), params[2:]
    except (ValueError, IndexError):
        return None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        return None
    return lat, lon, rest


def _dms(parts: list[str], hemisphere: str) -> float:
    if not 1 <= len(parts) <= 3:
        raise ValueError("not degrees, minutes, seconds")
    value = sum(float(p) / 60.0**k for k, p in enumerate(parts))
    return -value if hemisphere.upper() in ("S", "W") else value


def _heading(params: list[str], named: dict[str, str]) -> float | None:
    raw = named.get("heading")
    for p in params:
        for attr in p.split("_"):
            key, _, given = attr.partition(":")
            if key.strip().lower() == "heading":
                raw = given
    if raw is None:
        return None
    text = raw.strip().upper()
    if text in _WINDS:
        return _WINDS.index(text) * 22.5
    try:
        value = float(text)
    except ValueError:
        return None
    return value if 0 <= value <= 360 else None


def _templates(wikitext: str, names: tuple[str, ...]) -> list[tuple[list[str], dict[str, str]]]:
    out = []
    for m in _TEMPLATE.finditer(wikitext or ""):
        if m.group(1).strip().lower().replace("_", " ") not in names:
            continue
        params, named = [], {}
        for p in m.group(2).split("|"):
            key, eq, value = p.partition("=")
            if eq and key.strip().isidentifier():
                named[key.strip().lower()] = value.strip()
            else:
                params.append(p.strip())
        out.append((params, named))
    return out


def camera_location(wikitext: str) -> tuple[float, float, float | None] | None:
    """(lat, lon, heading or None) of the first readable camera location template."""
    for params, named in _templates(wikitext, CAMERA):
        found = _coordinates(params)
        if found:
            lat, lon, rest = found
            return lat, lon, _heading(rest, named)
    return None


def object_location(wikitext: str) -> tuple[float, float] | None:
    """(lat, lon) of a category page's ``{{Object location}}``."""
    for params, _ in _templates(wikitext, OBJECT):
        found = _coordinates(params)
        if found:
            return found[0], found[1]
    return None
