"""The three ways to reach the bucket, behind one interface: a local mirror folder (what
``s5cmd sync`` makes), its HTTPS address (the default), or ``s3://`` through pyarrow's S3
filesystem, anonymously.

A root does two things: :meth:`Root.fetch` copies one file into a scene (nothing when the
file is there already; a partial copy is resumed), and :meth:`Root.cached` gives the bucket's
metadata files (the index, ``categories.json``) from a cache folder, fetched once and
revalidated once a run (ETag and Last-Modified over HTTPS; size and time over S3), so the
230 MB index is not fetched again each run. A local mirror is read in place.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import quote, urlsplit

from doppel_data.bucket.layout import S3_REGION
from doppel_data.bucket.options import BucketConfig
from doppel_data.errors import RemoteError, UsageError
from doppel_data.scene.files import write_bytes_atomic
from doppel_data.web.http import NotFound, PoliteClient, Politeness, politeness_of

log = logging.getLogger(__name__)

ARROW_TRIES = 4  # S3 reads that fail are tried this often, with a growing pause
CHUNK = 1 << 20


MAX_PAGES = 1000  # listing pages followed at most (S3 gives up to 1,000 keys a page)
S3_NS = "{http://s3.amazonaws.com/doc/2006-03-01/}"


def parse_listing(body: bytes) -> tuple[list[str], str | None] | None:
    """The common prefixes (folders) of one ListObjectsV2 page and its continuation token
    (None: the last page); None when the body is not a listing. The server is someone else's:
    a document type (entities) is refused, not expanded."""
    import xml.etree.ElementTree as ET

    if b"<!DOCTYPE" in body[:4096].upper():
        return None
    try:
        root = ET.fromstring(body)
    except ET.ParseError:
        return None
    if root.tag not in ("ListBucketResult", S3_NS + "ListBucketResult"):
        return None

    def text(node: Any, name: str) -> str | None:
        found = node.find(S3_NS + name)
        found = node.find(name) if found is None else found
        return None if found is None or found.text is None else found.text

    folders = [
        value
        for node in [*root.findall(S3_NS + "CommonPrefixes"), *root.findall("CommonPrefixes")]
        if (value := text(node, "Prefix")) is not None
    ]
    truncated = (text(root, "IsTruncated") or "false").lower() == "true"
    token = text(root, "NextContinuationToken") if truncated else None
    if truncated and not token:
        raise RemoteError("a truncated bucket listing without NextContinuationToken")
    return folders, token


class Missing(UsageError):
    """The bucket has no such file."""


class Root(Protocol):
    where: str
    transferred: int  # bytes fetched this run

    def fetch(self, key: str, dest: Path) -> int: ...

    def cached(self, key: str) -> Path: ...

    def address(self, key: str) -> str:
        """What a photo's ``url`` column records for ``key``: where it was fetched from."""
        ...

    def folders(self, prefix: str) -> list[str] | None:
        """The names of the folders under ``prefix`` (a listing), or None where the root
        cannot list (HTTPS)."""
        ...


def open_bucket(config: BucketConfig) -> Root:
    """The root of ``--root``, with the politeness the options set."""
    return open_root(config.root, politeness_of(config), config.cache)


def open_root(spec: str, politeness: Politeness, cache_dir: Path) -> Root:
    """The root ``spec`` names: an http(s) URL, ``s3://bucket/prefix`` or a folder."""
    if spec.startswith(("http://", "https://")):
        return HttpRoot(spec, politeness, cache_dir)
    if spec.startswith("s3://"):
        from pyarrow import fs

        s3 = fs.S3FileSystem(anonymous=True, region=S3_REGION)
        return ArrowRoot(s3, spec.removeprefix("s3://").rstrip("/"), spec, cache_dir)
    folder = Path(spec).expanduser()
    if not folder.is_dir():
        raise UsageError(f"--root {spec}: no such folder (a mirror, an https URL or s3://)")
    from pyarrow import fs

    return ArrowRoot(fs.LocalFileSystem(), str(folder.resolve()), spec, None)


class HttpRoot:
    """The bucket over HTTPS, through the project's HTTP policy (retries, Retry-After)."""

    def __init__(self, base: str, politeness: Politeness, cache_dir: Path) -> None:
        self.base = base.rstrip("/") + "/"
        self.where = base
        host = urlsplit(base).hostname or ""
        self.client = PoliteClient(politeness, allowed_hosts={host})
        self.cache = cache_dir / host / urlsplit(base).path.strip("/")
        self.transferred = 0
        self._fresh: set[str] = set()
        self._lock = threading.Lock()

    def url(self, key: str) -> str:
        return self.base + quote(key, safe="/")

    def address(self, key: str) -> str:
        return self.url(key)

    def folders(self, prefix: str) -> list[str] | None:
        """The folders under ``prefix``, by S3's ListObjectsV2 over HTTPS (anonymous, as
        ``aws s3 ls --no-sign-request`` lists the bucket), page after page; None where the
        server does not list (403, 404, or an answer that is not a listing): then the caller
        probes."""
        want = prefix.strip("/") + "/"
        found: list[str] = []
        token: str | None = None
        for _ in range(MAX_PAGES):
            params = {"list-type": "2", "prefix": want, "delimiter": "/"}
            if token:
                params["continuation-token"] = token
            resp = self.client.get(self.base, params=params)
            if resp.status_code != 200:
                log.debug("%s does not list (HTTP %d): probing", self.base, resp.status_code)
                return None
            page = parse_listing(resp.content)
            if page is None:
                return None
            folders, token = page
            found += [f[len(want) :].strip("/") for f in folders if f.startswith(want)]
            if not token:
                return sorted(set(found))
        raise RemoteError(f"{self.base}: a listing of {want} longer than {MAX_PAGES} pages")

    def fetch(self, key: str, dest: Path) -> int:
        if dest.exists():
            return 0
        try:
            saved = self.client.save(self.url(key), dest)
        except NotFound:
            raise Missing(f"{self.url(key)}: not in the bucket") from None
        with self._lock:
            self.transferred += saved.bytes
        return saved.bytes

    def cached(self, key: str) -> Path:
        dest = self.cache / key
        if key in self._fresh:
            return dest
        meta = dest.with_name(dest.name + ".validators.json")
        old = json.loads(meta.read_text()) if meta.exists() and dest.exists() else None
        try:
            saved = self.client.save(self.url(key), dest, validators=old)
        except NotFound:
            raise Missing(f"{self.url(key)}: not in the bucket") from None
        self.transferred += saved.bytes
        if saved.fetched:
            write_bytes_atomic(meta, json.dumps(saved.validators).encode())
            log.info("fetched %s (%s bytes) into the cache", key, f"{saved.bytes:,}")
        self._fresh.add(key)
        return dest


class ArrowRoot:
    """A pyarrow filesystem: a local mirror (read in place) or S3 (cached like HTTPS)."""

    def __init__(self, filesystem: Any, base: str, where: str, cache_dir: Path | None) -> None:
        self.fs, self.base, self.where = filesystem, base, where
        self.cache = cache_dir / "s3" / base.strip("/") if cache_dir is not None else None
        self.transferred = 0
        self._fresh: set[str] = set()
        self._lock = threading.Lock()

    def address(self, key: str) -> str:
        """The key itself: a mirror's files (and S3's) are named by their bucket key."""
        return key

    def folders(self, prefix: str) -> list[str] | None:
        """One listing request (S3's ListObjectsV2 with a delimiter; a folder's entries)."""
        from pyarrow import fs

        selector = fs.FileSelector(f"{self.base}/{prefix.strip('/')}", allow_not_found=True)
        entries = self._retry(lambda: self.fs.get_file_info(selector), prefix)
        return sorted(e.base_name for e in entries if e.type == fs.FileType.Directory)

    def _info(self, key: str) -> Any:
        from pyarrow import fs

        info = self._retry(lambda: self.fs.get_file_info(f"{self.base}/{key}"), key)
        if info.type != fs.FileType.File:
            raise Missing(f"{self.where.rstrip('/')}/{key}: not in the bucket")
        return info

    def _retry(self, call: Any, key: str) -> Any:
        for attempt in range(ARROW_TRIES):
            try:
                return call()
            except OSError as e:
                if attempt == ARROW_TRIES - 1:
                    raise RemoteError(f"{self.where}: reading {key} kept failing ({e})") from None
                time.sleep(2.0**attempt)
        raise AssertionError("unreachable")

    def fetch(self, key: str, dest: Path) -> int:
        if dest.exists():
            return 0
        size = self._info(key).size
        partial = dest.with_name(dest.name + ".partial")
        partial.parent.mkdir(parents=True, exist_ok=True)
        written = self._retry(lambda: self._copy(key, partial), key)
        if partial.stat().st_size != size:
            raise RemoteError(f"{self.where}: {key} came {partial.stat().st_size:,} of {size:,} B")
        partial.replace(dest)
        with self._lock:
            self.transferred += written
        return int(written)

    def _copy(self, key: str, partial: Path) -> int:
        """From where the partial file ends (a resumed copy), to the end."""
        have = partial.stat().st_size if partial.exists() else 0
        written = 0
        with self.fs.open_input_file(f"{self.base}/{key}") as src, open(partial, "ab") as out:
            src.seek(have)
            while chunk := src.read(CHUNK):
                out.write(chunk)
                written += len(chunk)
        return written

    def cached(self, key: str) -> Path:
        if self.cache is None:  # a local mirror: read in place
            self._info(key)
            return Path(self.base) / key
        dest = self.cache / key
        if key in self._fresh:
            return dest
        info = self._info(key)
        stamp = {"size": info.size, "mtime": str(info.mtime)}
        meta = dest.with_name(dest.name + ".validators.json")
        if not (dest.exists() and meta.exists() and json.loads(meta.read_text()) == stamp):
            dest.unlink(missing_ok=True)
            dest.with_name(dest.name + ".partial").unlink(missing_ok=True)  # of the old file
            self.fetch(key, dest)
            write_bytes_atomic(meta, json.dumps(stamp).encode())
        self._fresh.add(key)
        return dest
