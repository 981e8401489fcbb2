"""A MegaScenes-shaped bucket made of the photos in ../shared/data, and an HTTP server for it.

Named as the real bucket is, by the account of a project that read its files
(varunm18/diffusion-time-machine: ``megascenes/s3.py``, ``index.py``, ``metadata.py``): the
index's ``image_name`` is the Commons file name with spaces and its ``image`` is
``commons/<subcat>/0/pictures/<that name>``, while the bucket's keys and COLMAP's image names
use underscores; one index name is in Unicode NFD where the keys are NFC; ``raw_metadata.json``
is the API's output in batches (``{"elements": [{"<pageid>": page}]}``, pages titled
``File:<name>``); a file filed under two subcategories is stored once in each.

The bucket has the published layout (README of MegaScenes/dataset): ``metadata/``
(``categories.json``, ``images_index.parquet``, ``subcat/AAA/BBB/subcats.json``), ``images/``
with ``raw_metadata.json`` and ``0/pictures/`` per subcategory, and ``databases/main/AAA/BBB/
database.db``: a real pycolmap database of the scene's pictures with its descriptors table
dropped, as published. ``databases/descriptors/`` holds a file no test may ever fetch.

The server serves a folder as S3 does: ETag and Last-Modified, 304 to a matching
If-None-Match, 206 to ``Range: bytes=N-``; it logs every request and can be told to fail
(503 with Retry-After, or a body cut short) for the paths of a rule.
"""

from __future__ import annotations

import base64
import email.utils
import hashlib
import json
import shutil
import sqlite3
import threading
import unicodedata
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qsl, unquote, urlsplit
from xml.sax.saxutils import escape as xml_escape

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

SCENE_ID = 7
CATEGORY = "Test_Basilica"
NO_SIDES_ID = 8
NO_SIDES = "Plain_Tower"
NORTH = "North_facade_of_Test_Basilica"
SOUTH = "South_facade_of_Test_Basilica"
PORTAL = "Main_portal_of_Test_Basilica"  # no direction word of its own: inherits north
ART = "North_facade_of_Test_Basilica_in_art"  # excluded: not photos
DETAILS = "Details_of_Test_Basilica"  # no direction
COLLECTION = "Media_from_the_north_facade_walk"  # a collection: not a side
LICENSES = {"CC BY-SA 4.0": "https://creativecommons.org/licenses/by-sa/4.0"}


PORTAL_FILE = "Portal (west) d'Église-0.jpg"  # parentheses, an apostrophe, an accent, a dash


@dataclass(frozen=True)
class Photo:
    file: str  # the Commons file name, with spaces (as the index and the titles spell it)
    source: str  # path under ../shared/data
    subcats: tuple[str, ...]
    page_id: int
    license: str = "CC BY-SA 4.0"

    @property
    def key(self) -> str:
        """The name in the bucket's keys and the database: underscores, NFC."""
        return unicodedata.normalize("NFC", self.file).replace(" ", "_")

    @property
    def index_name(self) -> str:
        """The index's ``image_name``: the portal's in NFD, the others as they are."""
        return unicodedata.normalize("NFD", self.file) if self.file == PORTAL_FILE else self.file


PORTAL_KEY = Photo(PORTAL_FILE, "", (), 0).key


def photos() -> list[Photo]:
    sc = [f"sacre_coeur/{n}" for n in _sacre_coeur()]
    return [
        *(Photo(f"North {k}.jpg", sc[k], (NORTH,), 100 + k) for k in (0, 1, 3)),
        Photo("North 2.jpg", sc[2], (NORTH, PORTAL), 102),  # stored twice, one side: north
        Photo(PORTAL_FILE, sc[4], (PORTAL,), 110),
        *(Photo(f"South {k}.jpg", sc[5 + k], (SOUTH,), 120 + k) for k in range(4)),
        Photo("Both sides.jpg", sc[9], (NORTH, SOUTH), 130),  # stored twice, opposite: none
        Photo(
            "Painting.jpg", "loftr_phototourism/london_bridge_19481797_2295892421.jpg", (ART,), 140
        ),
        Photo(
            "Detail.jpg",
            "loftr_phototourism/london_bridge_49190386_5209386933.jpg",
            (DETAILS,),
            150,
            license="All rights reserved",
        ),
        Photo(
            "Walk.jpg",
            "loftr_phototourism/london_bridge_78916675_4568141288.jpg",
            (COLLECTION,),
            160,
        ),
    ]


def _sacre_coeur() -> list[str]:
    from tests.conftest import SHARED_DATA

    return sorted(p.name for p in (SHARED_DATA / "sacre_coeur").glob("*.jpg"))[:10]


def folder(scene_id: int) -> str:
    digits = f"{scene_id:06d}"
    return f"{digits[:3]}/{digits[3:]}"


def build(root: Path, shared: Path) -> None:
    """The whole bucket under ``root``."""
    scene = root / "images" / folder(SCENE_ID) / "commons"
    index = []
    for p in photos():
        for sub in p.subcats:
            dest = scene / sub / "0" / "pictures" / p.key
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(shared / p.source, dest)
            index.append(_index_row(CATEGORY, sub, p))
    _raw_metadata(scene)
    tower = root / "images" / folder(NO_SIDES_ID) / "commons" / "Plain_Tower_at_night"
    (tower / "0" / "pictures").mkdir(parents=True)
    lonely = Photo("Tower.jpg", photos()[0].source, ("Plain_Tower_at_night",), 900)
    shutil.copyfile(shared / lonely.source, tower / "0" / "pictures" / lonely.key)
    index.append(_index_row(NO_SIDES, "Plain_Tower_at_night", lonely))
    meta = root / "metadata"
    meta.mkdir(parents=True)
    categories = {CATEGORY: SCENE_ID, NO_SIDES: NO_SIDES_ID, "Somewhere_else": 1234}
    (meta / "categories.json").write_text(json.dumps(categories))
    pq.write_table(pa.Table.from_pylist(index), meta / "images_index.parquet")
    graph = {
        CATEGORY: [NORTH, SOUTH, DETAILS, ART],
        NORTH: [PORTAL, ART],
        SOUTH: [],
        DETAILS: [],
        ART: [],
        PORTAL: [],
    }
    _write_json(
        meta / "subcat" / folder(SCENE_ID) / "subcats.json",
        {"main_category": CATEGORY, "graph": graph, "frontier": []},
    )
    _write_json(
        meta / "subcat" / folder(NO_SIDES_ID) / "subcats.json",
        {"main_category": NO_SIDES, "graph": {NO_SIDES: ["Plain_Tower_at_night"]}, "frontier": []},
    )
    db = _database(root, scene)
    _models(root, scene, db)
    secret = root / "databases" / "descriptors" / folder(SCENE_ID) / "descriptors.db.gz"
    secret.parent.mkdir(parents=True)
    secret.write_bytes(b"never fetch me")


MODEL_FILES = ("cameras.bin", "images.bin", "points3D.bin")  # as COLMAP 3.x wrote them
# model 1 of the scene: three photos of no side, with tracks chosen so that each pair's
# overlap is known (Walk-Detail: 5 of 10 points each, 0.5; Painting-Walk: 2 of 10 and of 4)
SMALL_MODEL = ("Walk.jpg", "Detail.jpg", "Painting.jpg")


def _models(root: Path, scene: Path, db: Path) -> None:
    """The scene's reconstructions as published (``colmap/<N>``, three files each): model 0's
    tracks are the scene's own verified matches linked across images (its "north" and
    "south" photos are one facade, so the model joins the two sides: a collapsed model),
    model 1 a small one written from chosen tracks. The tower's is where the README says
    (``sparses/0``), one camera and no image: a model with no pair."""
    from tests.colmap_models import write_model

    base = root / "reconstruct" / folder(SCENE_ID) / "colmap"
    names, tracks = tracks_from_matches(db)
    write_model(base / "0", names, tracks)
    names = [f"commons/{_sub(f)}/0/pictures/{f}" for f in SMALL_MODEL]
    write_model(base / "1", names, _small_tracks())
    tower = root / "reconstruct" / folder(NO_SIDES_ID) / "sparses" / "0"
    write_model(tower, [], [])


def tracks_from_matches(db: Path) -> tuple[list[str], list[np.ndarray]]:
    """Tracks as COLMAP's triangulation links them: every inlier match of every verified pair
    joins its two keypoints, and each group of joined keypoints seen in two images or more is
    a 3D point (deterministic, unlike a mapping: the fixture is the same on every machine)."""
    con = sqlite3.connect(db)
    names = dict(con.execute("SELECT image_id, name FROM images"))
    offsets, total = {}, 0
    for iid, rows in sorted(con.execute("SELECT image_id, rows FROM keypoints")):
        offsets[iid], total = total, total + rows
    parent = np.arange(total)

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for pair_id, rows, data in con.execute(
        "SELECT pair_id, rows, data FROM two_view_geometries WHERE rows >= 15"
    ):
        a, b = divmod(pair_id, 2147483647)  # COLMAP's pair id: the smaller image id first
        matches = np.frombuffer(data, np.uint32).reshape(rows, 2)
        for i, j in matches.tolist():
            ra, rb = root(offsets[a] + i), root(offsets[b] + j)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    con.close()
    ids = sorted(offsets)
    image_of = np.repeat(np.arange(len(ids)), np.diff([*[offsets[i] for i in ids], total]))
    groups: dict[int, set[int]] = {}
    for k in range(total):
        groups.setdefault(root(k), set()).add(int(image_of[k]))
    tracks = [sorted(g) for _, g in sorted(groups.items()) if len(g) >= 2]
    seen = sorted({i for t in tracks for i in t})  # a model holds the images it registered
    row = {i: k for k, i in enumerate(seen)}
    return [names[ids[i]] for i in seen], [np.array([row[i] for i in t]) for t in tracks]


def _sub(file: str) -> str:
    return next(p.subcats[0] for p in photos() if p.key == file)


def _small_tracks() -> list[list[int]]:
    """Walk sees points 0-9, Detail 5-14, Painting 8-11: Walk-Detail share 5 (0.5),
    Walk-Painting 2 (min(2/10, 2/4) = 0.2), Detail-Painting 4 (min(4/10, 4/4) = 0.4)."""
    sees = {0: range(0, 10), 1: range(5, 15), 2: range(8, 12)}
    return [[img for img, pts in sees.items() if p in pts] for p in range(15)]


SMALL_OVERLAPS = {("Detail.jpg", "Walk.jpg"): 0.5, ("Painting.jpg", "Walk.jpg"): 0.2}
SMALL_OVERLAPS[("Detail.jpg", "Painting.jpg")] = 0.4


def _index_row(cat: str, sub: str, p: Photo) -> dict:
    from PIL import Image

    from tests.conftest import SHARED_DATA

    with Image.open(SHARED_DATA / p.source) as im:
        width, height = im.size
    return {
        "cat": cat,
        "subcat": sub,
        "image": f"commons/{sub}/0/pictures/{p.index_name}",
        "image_name": p.index_name,
        "width": width,
        "height": height,
        "license_id": p.license.lower().replace(" ", "-"),
        "license_url": LICENSES.get(p.license),
        "license_short_name": p.license,
        "usage_terms": f"{p.license} license",
    }


def _raw_metadata(scene: Path) -> None:
    """One file per subcategory, the Commons API's output in batches of two pages, each
    page with its pageid, title, the extmetadata (an HTML author) and, for one photo, the
    EXIF position and heading."""
    by_sub: dict[str, list[dict]] = {}
    for p in photos():
        for sub in p.subcats:
            entry = {
                "pageid": p.page_id,
                "title": f"File:{p.file}",
                "imageinfo": [
                    {
                        "extmetadata": {
                            "Artist": {"value": f'<a href="//x">Author {p.page_id}</a>'},
                            "LicenseShortName": {"value": p.license},
                        },
                        "commonmetadata": [
                            {"name": "GPSLatitude", "value": 48.888},
                            {"name": "GPSLongitude", "value": 2.343},
                            {"name": "GPSImgDirection", "value": 180.0},
                        ]
                        if p.file == "North 0.jpg"
                        else [],
                    }
                ],
            }
            by_sub.setdefault(sub, []).append(entry)
    for sub, pages in by_sub.items():
        batches = [pages[k : k + 2] for k in range(0, len(pages), 2)]
        elements = [{str(page["pageid"]): page for page in batch} for batch in batches]
        _write_json(scene / sub / "raw_metadata.json", {"elements": elements})
    (scene / DETAILS / "raw_metadata.json").write_text("{not json")  # read leniently


def _write_json(path: Path, data: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))


def _database(root: Path, scene: Path) -> Path:
    """A real pycolmap database of every picture, named as in the bucket, descriptors
    dropped."""
    import pycolmap

    db = root / "databases" / "main" / folder(SCENE_ID) / "database.db"
    db.parent.mkdir(parents=True)
    base = scene.parent  # images/AAA/BBB: names start with commons/
    names = sorted(p.relative_to(base).as_posix() for p in base.rglob("pictures/*.jpg"))
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = 2048
    extraction.max_image_size = 640
    pycolmap.extract_features(
        db,
        base,
        image_names=names,
        camera_mode=pycolmap.CameraMode.PER_IMAGE,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )
    pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
    con = sqlite3.connect(db)
    con.execute("DROP TABLE descriptors")
    con.commit()
    con.execute("VACUUM")
    con.close()
    return db


def rename_database(db: Path, style: str) -> None:
    """Rewrite the database's image names with another documented prefix."""
    con = sqlite3.connect(db)
    rows = con.execute("SELECT image_id, name FROM images").fetchall()
    seen = set()
    for iid, name in rows:
        parts = name.split("/")  # commons/<subcat>/0/pictures/<file>
        new = {"commons": name, "subcat": "/".join(parts[1:]), "bare": "/".join(parts[2:])}
        if new[style] in seen:  # the same file under two subcategories: one name left
            con.execute("DELETE FROM images WHERE image_id = ?", (iid,))
            continue
        seen.add(new[style])
        con.execute("UPDATE images SET name = ? WHERE image_id = ?", (new[style], iid))
    con.commit()
    con.close()


# --- the server ------------------------------------------------------------------------------


@dataclass
class Rule:
    """Fail requests whose path contains ``part``: ``times`` of them, as ``kind``."""

    part: str
    kind: str  # "503" | "cut"
    times: int = 1


@dataclass
class BucketServer:
    root: Path
    log: list[tuple[str, int, int]] = field(default_factory=list)  # path, status, bytes
    rules: list[Rule] = field(default_factory=list)
    listing: bool = True  # answers S3's ListObjectsV2 (else 403 AccessDenied, as S3 may)
    page: int = 1000  # keys (and common prefixes) a listing page holds at most, as S3's
    _server: ThreadingHTTPServer | None = None

    @property
    def url(self) -> str:
        assert self._server is not None
        return f"http://127.0.0.1:{self._server.server_address[1]}/"

    def start(self) -> None:
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(self))
        threading.Thread(target=self._server.serve_forever, daemon=True).start()

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()

    def fetched(self) -> list[str]:
        """Paths whose body was sent (200 or 206)."""
        return [p for p, status, _ in self.log if status in (200, 206)]

    def rule_for(self, path: str) -> Rule | None:
        for rule in self.rules:
            if rule.part in path and rule.times > 0:
                rule.times -= 1
                return rule
        return None


def _handler(server: BucketServer) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            pass

        def do_GET(self) -> None:
            query = dict(parse_qsl(urlsplit(self.path).query))
            if query.get("list-type") == "2" and not urlsplit(self.path).path.strip("/"):
                return self._list(query)
            path = unquote(urlsplit(self.path).path).lstrip("/")
            target = (server.root / path).resolve()
            if server.root.resolve() not in target.parents or not target.is_file():
                return self._send(path, 404, b"")
            rule = server.rule_for(path)
            if rule is not None and rule.kind == "503":
                return self._send(path, 503, b"busy", {"Retry-After": "1"})
            data = target.read_bytes()
            stat = target.stat()
            etag = '"' + hashlib.md5(data).hexdigest() + '"'
            headers = {
                "ETag": etag,
                "Last-Modified": email.utils.formatdate(stat.st_mtime, usegmt=True),
            }
            if self.headers.get("If-None-Match") == etag:
                return self._send(path, 304, b"", headers)
            status, body = 200, data
            want = self.headers.get("Range", "")
            if want.startswith("bytes=") and want.endswith("-"):
                start = int(want[6:-1])
                if start >= len(data):
                    return self._send(path, 416, b"")
                status, body = 206, data[start:]
                headers["Content-Range"] = f"bytes {start}-{len(data) - 1}/{len(data)}"
            if rule is not None and rule.kind == "cut":
                headers["Content-Length"] = str(len(body))
                self._send(path, status, body[: len(body) // 2], headers, length=False)
                self.close_connection = True
                return None
            return self._send(path, status, body, headers)

        def _list(self, query: dict[str, str]) -> None:
            """ListObjectsV2 as S3 answers it: keys under ``prefix``, rolled up at
            ``delimiter`` into CommonPrefixes, in pages (``IsTruncated`` and an opaque
            ``NextContinuationToken``)."""
            if not server.listing:
                body = b'<?xml version="1.0"?><Error><Code>AccessDenied</Code></Error>'
                return self._send("?list-type=2", 403, body, {"Content-Type": "application/xml"})
            prefix, delimiter = query.get("prefix", ""), query.get("delimiter", "")
            keys = sorted(
                p.relative_to(server.root).as_posix() for p in server.root.rglob("*") if p.is_file()
            )
            entries: list[tuple[str, str]] = []  # (name, "key" | "prefix"), in key order
            for key in (k for k in keys if k.startswith(prefix)):
                rest = key[len(prefix) :]
                if delimiter and delimiter in rest:
                    folder = prefix + rest.split(delimiter, 1)[0] + delimiter
                    if not entries or entries[-1] != (folder, "prefix"):
                        entries.append((folder, "prefix"))
                else:
                    entries.append((key, "key"))
            after = query.get("continuation-token")
            if after:
                after = base64.urlsafe_b64decode(after.encode()).decode()
                entries = [e for e in entries if e[0] > after]
            limit = min(int(query.get("max-keys", 1000)), server.page)
            shown, more = entries[:limit], len(entries) > limit
            ns = "http://s3.amazonaws.com/doc/2006-03-01/"
            parts = [f'<?xml version="1.0" encoding="UTF-8"?><ListBucketResult xmlns="{ns}">']
            parts.append(f"<Prefix>{xml_escape(prefix)}</Prefix><KeyCount>{len(shown)}</KeyCount>")
            parts.append(f"<IsTruncated>{'true' if more else 'false'}</IsTruncated>")
            if more:
                token = base64.urlsafe_b64encode(shown[-1][0].encode()).decode()
                parts.append(f"<NextContinuationToken>{token}</NextContinuationToken>")
            for name, kind in shown:
                if kind == "key":
                    size = (server.root / name).stat().st_size
                    parts.append(
                        f"<Contents><Key>{xml_escape(name)}</Key><Size>{size}</Size></Contents>"
                    )
                else:
                    parts.append(
                        f"<CommonPrefixes><Prefix>{xml_escape(name)}</Prefix></CommonPrefixes>"
                    )
            parts.append("</ListBucketResult>")
            body = "".join(parts).encode()
            return self._send("?list-type=2", 200, body, {"Content-Type": "application/xml"})

        def _send(
            self,
            path: str,
            status: int,
            body: bytes,
            headers: dict[str, str] | None = None,
            length: bool = True,
        ) -> None:
            server.log.append((path, status, len(body)))
            self.send_response(status)
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            if length:
                self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    return Handler
