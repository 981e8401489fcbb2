"""The review page and its small JSON API, served by the standard library on 127.0.0.1.

Routes: ``/`` the page; ``/api/items`` both queues and the decisions so far; ``POST
/api/decide`` and ``POST /api/undo`` (each written to the scene's ``review.parquet`` before the
answer); ``/thumb`` and ``/pair`` JPEG thumbnails (the pair with its verified matches drawn).
Nothing is loaded from the network.

Protected as Jupyter's server is (docs/review.md): a random token per server, given in the
URL it prints and exchanged on the first visit for an HttpOnly, SameSite=Strict cookie; every
request without one of them is refused (403), and so is one whose ``Host`` is not this
server's (DNS rebinding), a POST that is not ``application/json`` (a plain HTML form can't
send that) or whose ``Origin`` is another site's. Every JSON answer is strict: an empty cell
is ``null``, never ``NaN``.
"""

from __future__ import annotations

import functools
import hmac
import io
import json
import logging
import math
import secrets
import threading
from http.cookies import SimpleCookie
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import parse_qs, urlparse

from doppel_data.colmap.database import Database
from doppel_data.images.drawing import matches_tile, thumbnail
from doppel_data.labels import decisions
from doppel_data.stages.review import record
from doppel_data.stages.review.catalog import SceneData, items
from doppel_data.stages.review.page import PAGE

log = logging.getLogger(__name__)


COOKIE = "doppel_review_token"


def strict(value: Any) -> Any:
    """``value`` with every NaN or infinity (an empty parquet cell) as None, numpy scalars
    as Python ones: what ``json.dumps(..., allow_nan=False)`` accepts and a browser parses."""
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str | bytes):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class Review:
    """The state behind the page: the scenes, one lock for every write, the token."""

    def __init__(self, data: dict[str, SceneData], n_pairs: int) -> None:
        self.data, self.n_pairs = data, n_pairs
        self.lock = threading.Lock()
        self.token = secrets.token_urlsafe(32)

    def listing(self) -> dict[str, Any]:
        return {"items": items(self.data, self.n_pairs), "decisions": self.decided()}

    def decided(self) -> dict[str, dict[str, Any]]:
        out = {}
        for name, d in self.data.items():
            for r in decisions.read_frame(d.scene).itertuples(index=False):
                key = (
                    f"image|{name}|{r.image_id}"
                    if r.kind == "image"
                    else f"pair|{name}|{r.image_a}|{r.image_b}"
                )
                out[key] = {"decision": r.decision, "direction": r.direction}
        return out

    def change(self, row: dict[str, Any], *, undo: bool) -> tuple[int, dict[str, Any]]:
        why = record.problem(self.data, row, undo=undo)
        if why:
            return 400, {"error": why}
        with self.lock:
            d = self.data[row["scene"]]
            record.undo(d, row) if undo else record.record(d, [row])
        return 200, {"decisions": self.decided()}

    @functools.lru_cache(maxsize=4096)  # noqa: B019 (one Review a process)
    def thumb(self, scene: str, image_id: str, height: int) -> bytes | None:
        d = self.data.get(scene)
        if d is None or image_id not in d.images.index:
            return None
        return _jpeg(thumbnail(d.scene.root / d.images.loc[image_id, "local_path"], height)[0])

    @functools.lru_cache(maxsize=1024)  # noqa: B019
    def pair(self, scene: str, a: str, b: str, height: int) -> bytes | None:
        d = self.data.get(scene)
        if d is None or a not in d.images.index or b not in d.images.index:
            return None
        la, lb = d.images.loc[a, "local_path"], d.images.loc[b, "local_path"]
        points = Database(d.scene.database).inlier_points(la, lb)
        return _jpeg(matches_tile(d.scene.root / la, d.scene.root / lb, points, height))


def _jpeg(image: Any) -> bytes:
    buf = io.BytesIO()
    image.save(buf, "JPEG", quality=85)
    return buf.getvalue()


def handler(review: Review, hosts: set[str]) -> type[BaseHTTPRequestHandler]:
    """Requests to ``review``; ``hosts``: the ``Host`` values this server answers to."""

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: Any) -> None:
            log.debug(format, *args)

        def _refused(self) -> str | None:
            """Why this request is refused (403), or None."""
            if self.headers.get("Host", "") not in hosts:
                return "unknown Host"
            query = parse_qs(urlparse(self.path).query).get("token", [""])[0]
            cookies = SimpleCookie(self.headers.get("Cookie", ""))
            cookie = cookies[COOKIE].value if COOKIE in cookies else ""
            if not any(hmac.compare_digest(t, review.token) for t in (query, cookie) if t):
                return "no valid token: open the URL that doppel-data review printed"
            return None

        def do_GET(self) -> None:
            why = self._refused()
            if why:
                self._json(403, {"error": why})
                return
            url = urlparse(self.path)
            q = {k: v[0] for k, v in parse_qs(url.query).items()}
            if url.path == "/":
                self._send(200, PAGE.encode(), "text/html; charset=utf-8", cookie=True)
            elif url.path == "/api/items":
                self._json(200, review.listing())
            elif url.path == "/thumb":
                self._image(review.thumb(q.get("scene", ""), q.get("image", ""), _height(q, 160)))
            elif url.path == "/pair":
                self._image(
                    review.pair(q.get("scene", ""), q.get("a", ""), q.get("b", ""), _height(q, 260))
                )
            else:
                self._json(404, {"error": "not found"})

        def do_POST(self) -> None:
            why = self._refused()
            kind = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
            origin = self.headers.get("Origin")
            if why is None and kind != "application/json":
                why = "a POST must be Content-Type: application/json"
            if why is None and origin is not None and origin != f"http://{self.headers['Host']}":
                why = f"cross-origin POST from {origin}"
            if why:
                self._json(403, {"error": why})
                return
            route = urlparse(self.path).path
            if route not in ("/api/decide", "/api/undo"):
                self._json(404, {"error": "not found"})
                return
            try:
                length = int(self.headers.get("Content-Length", "0"))
                row = json.loads(self.rfile.read(min(length, 1 << 16)) or b"{}")
            except ValueError:
                self._json(400, {"error": "the body must be JSON"})
                return
            if not isinstance(row, dict):
                self._json(400, {"error": "the body must be a JSON object"})
                return
            self._json(*review.change(row, undo=route == "/api/undo"))

        def _image(self, data: bytes | None) -> None:
            if data is None:
                self._json(404, {"error": "no such image"})
            else:
                self._send(200, data, "image/jpeg", cache=True)

        def _json(self, status: int, body: dict[str, Any]) -> None:
            self._send(
                status, json.dumps(strict(body), allow_nan=False).encode(), "application/json"
            )

        def _send(
            self, status: int, body: bytes, kind: str, cache: bool = False, cookie: bool = False
        ) -> None:
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "private, max-age=3600" if cache else "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.send_header("X-Frame-Options", "DENY")
            if cookie:
                self.send_header(
                    "Set-Cookie", f"{COOKIE}={review.token}; HttpOnly; SameSite=Strict; Path=/"
                )
            self.end_headers()
            self.wfile.write(body)

    return Handler


def _height(q: dict[str, str], default: int) -> int:
    try:
        return min(max(int(q.get("h", default)), 32), 1024)
    except ValueError:
        return default


def serve(review: Review, port: int, host: str = "127.0.0.1") -> ThreadingHTTPServer:
    """A server bound to ``host`` (port 0: a free one); the caller runs ``serve_forever``."""
    server = ThreadingHTTPServer((host, port), BaseHTTPRequestHandler)
    bound = server.server_address[1]
    names = {"127.0.0.1", "localhost", host}
    server.RequestHandlerClass = handler(review, {f"{n}:{bound}" for n in names})
    return server


def address(server: ThreadingHTTPServer, review: Review) -> str:
    """The URL to open: it carries the token."""
    host, port = server.server_address[:2]
    return f"http://{host!s}:{port}/?token={review.token}"
