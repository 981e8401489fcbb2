"""Names and paths that come from users or files, checked once: nothing escapes its root.

A scene name becomes a folder under ``--out``; a manifest path is resolved under its dataset
root; a URL must be http(s). Each check raises a
:class:`~doppel_data.errors.UsageError` that names the offending value.
"""

from __future__ import annotations

import re
from pathlib import Path, PurePosixPath
from urllib.parse import urlsplit

from doppel_data.errors import UsageError

MAX_NAME = 120
_BAD_CHARS = re.compile(r"[/\\\x00-\x1f\x7f]")


def scene_name(name: str, *, where: str = "--scene") -> str:
    """A scene folder name: one path component, not empty, not ``.``/``..``, not hidden."""
    if not isinstance(name, str) or not name.strip():
        raise UsageError(f"{where}: a scene name can't be empty")
    if _BAD_CHARS.search(name):
        raise UsageError(f"{where} {name!r}: a scene name is one folder name (no / or \\)")
    if name.startswith(".") or name != name.strip():
        raise UsageError(f"{where} {name!r}: a scene name can't start with '.' or a space")
    if len(name) > MAX_NAME:
        raise UsageError(f"{where} {name[:40]!r}...: a scene name has at most {MAX_NAME} chars")
    return name


def relative(path: str, *, where: str) -> PurePosixPath:
    """A relative path with no ``..`` and no empty or absolute part (from a manifest)."""
    if not isinstance(path, str) or not path:
        raise UsageError(f"{where}: empty path")
    p = PurePosixPath(path)
    if p.is_absolute() or "\\" in path or any(part in ("..", ".") for part in path.split("/")):
        raise UsageError(f"{where} {path!r}: paths must be relative, without '..'")
    if "" in path.split("/"):
        raise UsageError(f"{where} {path!r}: paths can't hold empty parts")
    return p


def inside(root: Path, path: str, *, where: str, links: bool = False) -> Path:
    """``root/path`` for a path that came from elsewhere (a release, a bucket, an hloc
    folder): relative, without ``..``, and still inside ``root`` once links are resolved;
    else a one-line UsageError. Every writer of such a path goes through this. ``links``: a
    reader of a folder that links files by design (an export's photos) checks the path's
    form alone."""
    relative(path, where=where)
    target = root / path
    if not links and not target.resolve().is_relative_to(root.resolve()):
        raise UsageError(f"{where} {path!r}: resolves outside {root}")
    return target


def http_url(url: str, *, where: str = "--api-url") -> str:
    """An http(s) URL with a host, or a one-line UsageError."""
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise UsageError(f"{where} {url!r}: give an http:// or https:// URL of api.php")
    return url
