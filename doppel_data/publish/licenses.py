"""License families and the rules of ``split --licenses`` (light: the CLI's help reads it).

Commons gives short names (``CC BY-SA 4.0``, ``Public domain``, ``PD-self``); the rules match
families (``cc by-sa``), so every version of a license is one entry. Local sources carry their
own label: synth ``CC0``, import-folder ``own photo``, MegaDepth ``MegaDepth (see its terms)``.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable
from typing import Any

from doppel_data.errors import UsageError

SOURCES = {
    "commons": "commons",
    "megascenes": "megascenes",  # a Commons photo of MegaScenes whose page id is unknown
    "megadepth": "megadepth",
    "synth": "synth",
    "folder": "folder",
}


def source_of(image_id: str) -> str:
    """commons, megascenes, megadepth, synth or folder, from an image id's prefix."""
    return SOURCES.get(image_id.split(":", 1)[0], "unknown")


# what --licenses accepts: license families, each matched by the short names Commons (and our
# local sources) give; the default allows the free licenses Commons hosts and the local labels
FAMILIES = (
    "public domain",
    "cc0",
    "cc by",
    "cc by-sa",
    "cc by-nc",
    "cc by-nd",
    "cc by-nc-sa",
    "cc by-nc-nd",
    "gfdl",
    "own photo",
    "megadepth",
)
DEFAULT_LICENSES = "public domain,cc0,cc by,cc by-sa,own photo,megadepth"
NO_AUTHOR_OK = {"public domain", "cc0"}
LOCAL = {"folder", "synth", "megadepth"}  # their own label; the importer is the author


@functools.lru_cache(maxsize=4096)  # a few names, each on thousands of images
def license_family(name: object) -> str | None:
    """``CC BY-SA 4.0`` -> ``cc by-sa``; ``Public domain``, ``PD-self`` -> ``public domain``;
    None for a name of no known family."""
    if not isinstance(name, str) or not name.strip():
        return None
    text = " ".join(name.lower().replace("_", " ").split())
    if text.startswith(("public domain", "pd", "cc-pd", "cc pdm")):
        return "public domain"
    if text.startswith(("cc0", "cc-zero", "cc zero")):
        return "cc0"
    if text.startswith(("cc by", "cc-by", "creative commons attribution")):
        for long, short in (
            ("creative commons attribution", "cc by"),
            ("share alike", "sa"),
            ("sharealike", "sa"),
            ("noncommercial", "nc"),
            ("non commercial", "nc"),
            ("noderivatives", "nd"),
            ("no derivatives", "nd"),
            ("noderivs", "nd"),
        ):
            text = text.replace(long, short)
        parts = text.replace("-", " ").split()[2:]
        terms = [p for p in parts if p in ("sa", "nc", "nd")]
        # the rest: a version (4.0) or a jurisdiction (de); anything else is no CC license
        if any(p not in terms and not re.fullmatch(r"[\d.]+|[a-z]{2}", p) for p in parts):
            return None
        return "cc by" + ("-" + "-".join(terms) if terms else "")
    if text.startswith("gfdl"):
        return "gfdl"
    if text.startswith("own photo"):
        return "own photo"
    if text.startswith("megadepth"):
        return "megadepth"
    return None


def allowed_families(value: str) -> set[str]:
    """The ``--licenses`` list; an entry of no known family is refused (exit 2)."""
    out = set()
    for entry in (e.strip() for e in value.split(",") if e.strip()):
        family = license_family(entry) or (entry.lower() if entry.lower() in FAMILIES else None)
        if family is None:
            raise UsageError(
                f"--licenses {entry!r}: not a license family; use some of {', '.join(FAMILIES)}"
            )
        out.add(family)
    return out


def refusals(images: Iterable[Any], allowed: set[str]) -> dict[str, str]:
    """image_id -> why its license keeps it out of every set (images.parquet rows, as
    ``itertuples`` gives them)."""
    out = {}
    for r in images:
        family = license_family(getattr(r, "license", None))
        source = source_of(r.image_id)
        author = getattr(r, "artist", None)
        if family is None:
            lic = getattr(r, "license", None)
            given = isinstance(lic, str) and lic.strip()  # not None, not a pandas NaN
            out[r.image_id] = f"license {lic!r} not known" if given else "no license recorded"
        elif family not in allowed:
            out[r.image_id] = f"license {family} not allowed"
        elif (
            source not in LOCAL
            and family not in NO_AUTHOR_OK
            and not (isinstance(author, str) and author.strip())
        ):
            out[r.image_id] = f"no author recorded ({family} needs one)"
    return out
