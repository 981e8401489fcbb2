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
    "Template:Location": "Camera location: {{{1}}}, {{{2}}}",
    "Template:Object location": "Object location: {{{1}}}, {{{2}}}",
}

# A second landmark with a position ({{Object location}}): geometry labels its photos too.
GEO_ROOT = "Geo Arch"
GEO_NORTH = "North facade of Geo Arch"
GEO_SOUTH = "South facade of Geo Arch"
GEO_AT = (48.8738, 2.2950)
GEO_CATEGORIES = {
    GEO_ROOT: f"{{{{Object location|{GEO_AT[0]}|{GEO_AT[1]}}}}}\nA landmark with a position.",
    GEO_NORTH: f"[[Category:{GEO_ROOT}]]",
    GEO_SOUTH: f"[[Category:{GEO_ROOT}]]",
}
# title -> (categories, camera (bearing from the landmark, metres, heading or None) or None,
# how it is given (exif or template), expected direction, label_source, geo_reason)
GEO_FILES: dict[
    str,
    tuple[
        list[str], tuple[float, float, float | None] | None, str, str | None, str | None, str | None
    ],
] = {
    "Geo north both.jpg": ([GEO_NORTH], (5, 150, 185), "exif", "north", "both", None),
    "Geo south both.jpg": ([GEO_SOUTH], (170, 120, None), "exif", "south", "both", None),
    "Geo flat north.jpg": ([GEO_ROOT], (350, 80, 170), "exif", "north", "geometry", None),
    "Geo flat south.jpg": ([GEO_ROOT], (185, 300, 10), "exif", "south", "geometry", None),
    "Geo flat east tpl.jpg": ([GEO_ROOT], (92, 60, 270), "template", "east", "geometry", None),
    "Geo flat far.jpg": ([GEO_ROOT], (0, 3000, 180), "exif", None, None, "too far"),
    "Geo flat away.jpg": ([GEO_ROOT], (0, 100, 0), "exif", None, None, "looks away"),
    "Geo flat corner.jpg": ([GEO_ROOT], (44, 100, None), "exif", None, None, "oblique"),
    "Geo conflict.jpg": ([GEO_NORTH], (180, 100, 0), "exif", None, "conflict", None),
    "Geo flat nothing.jpg": ([GEO_ROOT], None, "exif", None, None, "no position"),
}

# A third landmark whose photos carry every kind of license record the rule must judge.
LIC_ROOT = "License Arch"
LIC_NORTH = "North facade of License Arch"
LIC_CATEGORIES = {LIC_ROOT: "A landmark of many licenses.", LIC_NORTH: f"[[Category:{LIC_ROOT}]]"}
# title -> (artist or None, license or None, why the default rule refuses it or None)
LICENSE_FILES: dict[str, tuple[str | None, str | None, str | None]] = {
    "Lic by-sa.jpg": ("<b>Ann</b> Author", "CC BY-SA 4.0", None),
    "Lic by.jpg": ("Bo Builder", "CC BY 2.0", None),
    "Lic cc0 anonymous.jpg": (None, "CC0", None),
    "Lic pd anonymous.jpg": (None, "Public domain", None),
    "Lic by-sa anonymous.jpg": (None, "CC BY-SA 3.0", "no author recorded (cc by-sa needs one)"),
    "Lic nc.jpg": ("Cy Commercial", "CC BY-NC 2.0", "license cc by-nc not allowed"),
    "Lic none.jpg": ("Di Nolicense", None, "no license recorded"),
    "Lic odd.jpg": ("Ed Odd", "Attribution only", "license 'Attribution only' not known"),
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
    for name, text in {**CATEGORIES, **GEO_CATEGORIES, **LIC_CATEGORIES}.items():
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
    _add_geo(upload)
    _add_licensed(upload)
    wiki.import_images(upload)
    wiki.run_jobs()
    for path in (wiki.data / "images").rglob("Gone_1.jpg"):
        path.unlink()
    shutil.rmtree(upload)


def _add_licensed(upload: Path) -> None:
    for n, (title, (artist, lic, _)) in enumerate(LICENSE_FILES.items()):
        fields = [("artist", artist), ("license", lic)]
        meta = "".join(f"|{k}={v}" for k, v in fields if v is not None)
        (upload / title).write_bytes(_image(700 + n))
        (upload / f"{title}.txt").write_text(f"{{{{Meta{meta}}}}}\n[[Category:{LIC_NORTH}]]\n")


def _add_geo(upload: Path) -> None:
    """The Geo Arch photos: the camera in their EXIF (as a phone writes it) or in a
    {{Location}} template on their page."""
    from doppel_data.labels.exif import gps_exif
    from doppel_data.labels.geo import destination

    for n, (title, (cats, camera, how, *_)) in enumerate(GEO_FILES.items()):
        data, text = _image(500 + n), description(cats, 500 + n)
        if camera is not None:
            lat, lon = destination(*GEO_AT, camera[0], camera[1])
            if how == "exif":
                buf = io.BytesIO()
                Image.open(io.BytesIO(data)).save(buf, "JPEG", exif=gps_exif(lat, lon, camera[2]))
                data = buf.getvalue()
            else:
                heading = f"|heading:{camera[2]:g}" if camera[2] is not None else ""
                text = f"{{{{Location|{lat:.6f}|{lon:.6f}{heading}}}}}\n" + text
        (upload / title).write_bytes(data)
        (upload / f"{title}.txt").write_text(text)
