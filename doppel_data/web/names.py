"""Names on a wiki: Commons' API address, category titles, scene folder slugs."""

from __future__ import annotations

import re
import unicodedata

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
