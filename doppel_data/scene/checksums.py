"""``SHA256SUMS`` of an export, in the format ``sha256sum -c`` reads, and its check.

Shared by every export (the writer) and ``validate --export`` (the reader); the one sha256
of a file that markers and Croissant metadata record too.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path

from doppel_data.errors import UsageError
from doppel_data.scene import paths
from doppel_data.scene.files import write_bytes_atomic

FILE = "SHA256SUMS"


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def files_under(folder: Path, skip: Iterable[str] = ()) -> list[str]:
    """Every file (or link to one) under ``folder``, relative and sorted; ``skip``: names
    relative to ``folder`` and folders (with a trailing ``/``) to leave out."""
    skipped = set(skip)
    out = []
    for path in folder.rglob("*"):
        rel = path.relative_to(folder).as_posix()
        if rel in skipped or any(rel.startswith(s) for s in skipped if s.endswith("/")):
            continue
        if path.is_file():
            out.append(rel)
    return sorted(out)


def verify(folder: Path, *, what: str, needs: Iterable[str] = ()) -> None:
    """Refuse (one line, exit 2) a folder made elsewhere whose files are not as its
    ``SHA256SUMS`` says, or whose sums leave out a file the reader needs: before the reader
    writes anything."""
    found = problems(folder)
    listed = read(folder)
    found += [f"{rel}: not listed in {FILE}" for rel in needs if rel not in listed]
    if found:
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        raise UsageError(f"{folder}: {found[0]}{more}; {what} is not as it was published")


def write(folder: Path, files: Iterable[str]) -> Path:
    """``folder/SHA256SUMS`` over ``files`` (relative paths; links are followed)."""
    lines = [f"{sha256_file(folder / rel)}  {rel}\n" for rel in sorted(files)]
    write_bytes_atomic(folder / FILE, "".join(lines).encode())
    return folder / FILE


def read(folder: Path) -> dict[str, str]:
    """path -> sha256, as written; {} when there is no file."""
    path = folder / FILE
    if not path.is_file():
        return {}
    out = {}
    for line in path.read_text(errors="replace").splitlines():
        digest, _, rel = line.partition("  ")
        out[rel] = digest
    return out


def problems(folder: Path) -> list[str]:
    """Each listed file that is missing, whose bytes changed, or whose path would leave the
    folder (a file made elsewhere is untrusted: nothing outside it is read), one line each."""
    sums = read(folder)
    if not sums:
        return [f"{FILE}: missing or empty"]
    out = []
    for rel, digest in sums.items():
        try:
            path = paths.inside(folder, rel, where=FILE, links=True)
        except UsageError as e:
            out.append(str(e))
            continue
        if not path.is_file():
            out.append(f"{rel}: listed in {FILE} but missing")
        elif sha256_file(path) != digest:
            out.append(f"{rel}: its sha256 differs from {FILE} (changed after the export)")
    return out
