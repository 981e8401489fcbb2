"""Names and text on a wiki: Commons' API address, category titles, scene folder slugs,
metadata values as plain text."""

from __future__ import annotations

import html
import re
import unicodedata
from typing import Any

COMMONS_API = "https://commons.wikimedia.org/w/api.php"


def category_title(name: str) -> str:
    """``North facade`` or ``Category:North_facade`` -> ``Category:North facade``."""
    name = name.strip().replace("_", " ")
    if name.lower().startswith("category:"):
        name = name[len("category:") :]
    name = name.strip()
    return f"Category:{name[:1].upper()}{name[1:]}"


def slug(text: str) -> str:
    """A folder name: ``Category:Arc de Triomphe de l'Étoile`` -> ``arc_de_triomphe_de_l_etoile``"""
    text = category_title(text).removeprefix("Category:")
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode()
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_") or "scene"


def plain_text(value: Any) -> str | None:
    """An extmetadata value (an HTML fragment, or ``{"value": ...}``) as its text."""
    if isinstance(value, dict):
        value = value.get("value")
    if value is None:
        return None
    text = html.unescape(re.sub(r"<[^>]+>", "", str(value)))
    return re.sub(r"\s+", " ", text).strip() or None
