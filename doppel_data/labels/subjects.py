"""Categories that hold no photos of a building's outside, whatever their direction words.

"North facade of X in art" is paintings, "Interior of the north transept" shows no facade,
"Media from Wiki Loves Monuments" and "PD-old" are collections by source or license. Such a
category gets no label and passes none on: the crawl, ``megascenes`` and ``discover`` read
this one rule. Names are compared as words, accents and case folded
(:func:`doppel_data.labels.directions.tokenize`).
"""

from __future__ import annotations

import re

from doppel_data.labels.directions import tokenize

# word sequences anywhere in the name: art, maps and plans, insides, objects
NOT_PHOTOS = tuple(
    tuple(p.split())
    for p in (
        "in art",
        "paintings",
        "drawings",
        "engravings",
        "prints",
        "postcards",
        "maps",
        "plans",
        "floor plans",
        "diagrams",
        "models",
        "logos",
        "stamps",
        "coins",
        "videos",
        "interior",
        "interiors",
        "inside",
        "interieur",
        "interno",
        "interni",
        "innenansichten",
        "innenraum",
    )
)
# collections by source, author or license: first words of the name
COLLECTIONS = tuple(
    tuple(p.split())
    for p in (
        "media from",
        "images from",
        "photos from",
        "files from",
        "files by",
        "photographs by",
        "photos by",
        "images by",
        "uploaded",
        "pd",
        "cc by",
        "cc zero",
        "gfdl",
        "quality images",
        "featured pictures",
        "valued images",
        "wiki loves",
        "media needing",
        "taken with",
    )
)


_COLLECTION = re.compile("^ (" + "|".join(re.escape(" ".join(w)) for w in COLLECTIONS) + ") ")
_NOT_PHOTOS = re.compile(" (" + "|".join(re.escape(" ".join(w)) for w in NOT_PHOTOS) + ") ")


def excluded(name: str) -> str | None:
    """Why a category's photos are not of a building's outside, or None."""
    text = " " + " ".join(tokenize(name)) + " "
    if m := _COLLECTION.search(text):
        return f"a collection ('{m.group(1)} ...'), not a side"
    if m := _NOT_PHOTOS.search(text):
        return f"not photos of the outside ('{m.group(1)}')"
    return None
