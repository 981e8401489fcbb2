"""Rewriting files of a finished folder all or nothing: a takedown (``remove``) and hydrate
change every set of a manifest folder at once, and a reader may never see some sets changed
and others not beside a done marker.

1. The new files are written into ``.doppel/rewrite/`` (:func:`staging`), whole.
2. :func:`swap_in` writes the journal ``.doppel/rewrite.json`` (the names to move) last: from
   then on the rewrite is decided, and every later step only carries it out.
3. The steps (:func:`steps`), each one rename: the folder's done markers (split's, hydrate's)
   set aside, each new file renamed over the old one, the markers put back, the journal
   dropped.

Killed before the journal, the folder holds its old files and its marker (the staged files are
discarded by the next rewrite). Killed after it, the markers are either still in place (with
the old files) or set aside (readers refuse the folder: no marker), until :func:`finish`,
which the next run of the stage calls first, carries out the steps that are left.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

from doppel_data.scene.files import write_json
from doppel_data.scene.folder import MARKERS

GUARDED = ("split", "hydrate")  # the markers readers take a manifest folder as finished by


def staging(folder: Path) -> Path:
    """An empty folder to write the new files into (what an unfinished rewrite left there,
    before its journal, is dropped)."""
    path = folder / MARKERS / "rewrite"
    if not _journal(folder).is_file():
        shutil.rmtree(path, ignore_errors=True)
    path.mkdir(parents=True, exist_ok=True)
    return path


def swap_in(folder: Path) -> None:
    """Decide the rewrite staged in :func:`staging` (the journal, written last), then carry
    it out."""
    names = sorted(p.name for p in (folder / MARKERS / "rewrite").iterdir())
    write_json(_journal(folder), {"files": names})
    finish(folder)


def finish(folder: Path) -> bool:
    """Carry out what is left of a decided rewrite (none: nothing to do); whether there was
    one."""
    found = steps(folder)
    for _, step in found:
        step()
    return bool(found)


def steps(folder: Path) -> list[tuple[str, Callable[[], None]]]:
    """The renames a decided rewrite still needs, in order, each named (a kill lands
    between two of them); none without a journal."""
    journal = _journal(folder)
    if not journal.is_file():
        return []
    names = json.loads(journal.read_text())["files"]
    new = folder / MARKERS / "rewrite"
    marks = folder / MARKERS
    out: list[tuple[str, Callable[[], None]]] = []
    for stage in GUARDED:
        done, aside = marks / f"{stage}.json", marks / f"{stage}.json.rewriting"
        if done.is_file():
            out.append((f"set {stage}'s marker aside", _mover(done, aside)))
    for name in names:
        if (new / name).is_file():
            out.append((f"swap in {name}", _mover(new / name, folder / name)))
    for stage in GUARDED:
        done, aside = marks / f"{stage}.json", marks / f"{stage}.json.rewriting"
        if done.is_file() or aside.is_file():
            out.append((f"put {stage}'s marker back", _mover(aside, done)))
    out.append(("drop the journal", lambda: _end(folder)))
    return out


def discard(folder: Path) -> None:
    """Forget a rewrite staged or decided in ``folder``: a stage that writes the folder's
    files anew (split) must not have an older takedown's files swapped in over its own later.
    A split from the scenes writes every photo back and a card of its own, so a takedown is
    run again after it (docs/publish.md)."""
    _end(folder)


def _mover(source: Path, dest: Path) -> Callable[[], None]:
    def move() -> None:
        if source.is_file():
            os.replace(source, dest)

    return move


def _end(folder: Path) -> None:
    _journal(folder).unlink(missing_ok=True)
    shutil.rmtree(folder / MARKERS / "rewrite", ignore_errors=True)


def _journal(folder: Path) -> Path:
    return folder / MARKERS / "rewrite.json"
