"""The test wiki's content: a landmark with every case the crawler must get right.

``EXPECTED`` says, for each file title, the label and status a default crawl must give it.
"""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
from PIL import Image

from tests.mediawiki.wiki import LocalWiki

ROOT = "Test Arch"
NORTH = "North facade of Test Arch"
RELIEFS = "Reliefs of Test Arch"
DETAILS = "Reliefs of Test Arch, details"
DEEPER = "Reliefs of Test Arch, details, deeper"
TOO_DEEP = "Reliefs of Test Arch, far too deep"
SOUTH = "Façade sud de Test Arch"
EAST = "Ostfassade des Test-Bogens"
WEST = "Lato ovest dell'Arco di prova"
SOFT = "Test Arch — photos 2019"
CAROLINA = "Test Arch replica in North Carolina"
CAROLINA_SUB = "North Carolina facade photos"
NIGHT = "Test Arch at night"
LARGE = "North side of Test Arch (large set)"
N_LARGE = 130
UNICODE_TITLE = "Façade sud — «vue» (1), été.jpg"

CATEGORIES = {
    ROOT: f"A test landmark.\n[[Category:{DETAILS}]]",  # a cycle: root inside a descendant
    f"{ROOT} (old name)": f"#REDIRECT [[:Category:{ROOT}]]",
    NORTH: f"[[Category:{ROOT}]]",
    RELIEFS: f"[[Category:{NORTH}]]",
    DETAILS: f"[[Category:{RELIEFS}]]",
    DEEPER: f"[[Category:{DETAILS}]]",
    TOO_DEEP: f"[[Category:{DEEPER}]]",
    SOUTH: f"[[Category:{ROOT}]]",
    "Old south category": f"#REDIRECT [[:Category:{SOUTH}]]\n[[Category:{ROOT}]]",
    EAST: f"[[Category:{ROOT}]]",
    SOFT: f"{{{{Category redirect|{WEST}}}}}\n[[Category:{ROOT}]]",
    WEST: "Only reachable through a soft redirect.",
    CAROLINA: f"[[Category:{ROOT}]]",
    CAROLINA_SUB: f"[[Category:{CAROLINA}]]",
    NIGHT: f"[[Category:{ROOT}]]",
    LARGE: f"[[Category:{NORTH}]]",
}
TEMPLATES = {
    "Template:Category redirect": "This category moved to [[:Category:{{{1}}}]].",
    "Template:Meta": "Author: {{{artist}}}; license: {{{license}}}",
}

# file title -> (categories, expected direction, expected status); bytes made by _image(seed).
FILES: dict[str, tuple[list[str], str | None, str]] = {
    "North 1.jpg": ([NORTH], "north", "ok"),
    "North 1 copy.jpg": ([NORTH], "north", "skipped"),  # same bytes as North 1
    "Relief 1.jpg": ([RELIEFS, NORTH], "north", "ok"),  # in two categories
    "Detail 1.jpg": ([DETAILS], "north", "ok"),
    "Deeper 1.jpg": ([DEEPER], "north", "ok"),
    "Too deep 1.jpg": ([TOO_DEEP], None, "absent"),
    UNICODE_TITLE: ([SOUTH], "south", "ok"),
    "South 2.png": ([SOUTH], "south", "ok"),
    "East 1.jpg": ([EAST], "east", "ok"),
    "West 1.jpg": ([WEST], "west", "ok"),
    "Conflict 1.jpg": ([NORTH, SOUTH], None, "skipped"),
    "Twin a.jpg": ([NORTH], None, "skipped"),  # same bytes as Twin b, filed as south
    "Twin b.jpg": ([SOUTH], None, "skipped"),
    "Carolina 1.jpg": ([CAROLINA], None, "skipped"),
    "Carolina 2.jpg": ([CAROLINA_SUB], None, "skipped"),
    "Night 1.jpg": ([NIGHT], None, "skipped"),
    "Drawing.svg": ([NORTH], "north", "skipped"),
    "Anim.gif": ([NORTH], "north", "skipped"),
    "Document.pdf": ([NORTH], "north", "skipped"),
    "Gone 1.jpg": ([NORTH], "north", "failed"),  # description stays, file deleted on disk
    "Missing north.jpg": ([NORTH], "north", "skipped"),  # description page only, no upload
}
FILES.update({f"Large {i:03d}.jpg": ([LARGE], "north", "ok") for i in range(N_LARGE)})
SAME_BYTES = {"North 1 copy.jpg": "North 1.jpg", "Twin b.jpg": "Twin a.jpg"}


def _image(seed: int, fmt: str = "JPEG", size: tuple[int, int] = (320, 240)) -> bytes:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (size[1] // 16, size[0] // 16, 3), dtype=np.uint8)
    im = Image.fromarray(small).resize(size, Image.Resampling.NEAREST)
    buf = io.BytesIO()
    im.save(buf, fmt)
    return buf.getvalue()


def _bytes(title: str, seed: int) -> bytes:
    ext = title.rsplit(".", 1)[1]
    if ext == "svg":
        return b'<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"><rect/></svg>'
    if ext == "pdf":
        return b"%PDF-1.4\n1 0 obj<</Type/Catalog>>endobj\ntrailer<</Root 1 0 R>>\n%%EOF\n"
    fmt = {"jpg": "JPEG", "png": "PNG", "gif": "GIF"}[ext]
    size = (96, 64) if title.startswith("Large") else (320, 240)
    return _image(seed, fmt, size)


def description(categories: list[str], n: int) -> str:
    cats = "\n".join(f"[[Category:{c}]]" for c in categories)
    return (
        f"{{{{Meta|artist=<span>Photographer {n}</span> &amp; friends|license=CC BY-SA 4.0"
        f"|license_url=https://creativecommons.org/licenses/by-sa/4.0}}}}\n{cats}\n"
    )


def build(wiki: LocalWiki, work: Path) -> None:
    """Install the wiki and fill it; the server is not started."""
    wiki.install()
    for title, text in TEMPLATES.items():
        wiki.edit(title, text)
    for name, text in CATEGORIES.items():
        wiki.edit(f"Category:{name}", text)
    upload = work / "upload"
    upload.mkdir(parents=True)
    made: dict[str, bytes] = {}
    for n, (title, (cats, _, _)) in enumerate(FILES.items()):
        if title == "Missing north.jpg":
            wiki.edit(f"File:{title}", description(cats, n))
            continue
        data = made[SAME_BYTES[title]] if title in SAME_BYTES else _bytes(title, n)
        made[title] = data
        (upload / title).write_bytes(data)
        (upload / f"{title}.txt").write_text(description(cats, n))
    wiki.import_images(upload)
    wiki.run_jobs()
    for path in (wiki.data / "images").rglob("Gone_1.jpg"):
        path.unlink()
    shutil.rmtree(upload)
