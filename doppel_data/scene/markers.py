"""Done markers: one writer, one reader, for every stage of every folder.

A stage writes ``<folder>/.doppel/<stage>.json`` as its last act. The marker holds the
fingerprint of the settings that made the output (:func:`doppel_data.config.fingerprint`),
the sha256 of every input file the stage read, and the stage's own counts. A marker is
*current* when both still match: the build skips such a stage, and redoes it when either
changed (other settings, or an earlier stage that wrote other files).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from doppel_data.scene.checksums import sha256_file
from doppel_data.scene.files import write_json
from doppel_data.scene.folder import MARKERS
from doppel_data.version import __version__


def marker_path(folder: Path, stage: str) -> Path:
    return folder / MARKERS / f"{stage}.json"


def file_hash(path: Path) -> str | None:
    """sha256 of a file, None when it is absent (an optional input)."""
    return sha256_file(path) if path.is_file() else None


def hash_inputs(inputs: dict[str, Path]) -> dict[str, str | None]:
    return {name: file_hash(path) for name, path in sorted(inputs.items())}


def write(
    folder: Path,
    stage: str,
    *,
    settings: str,
    inputs: dict[str, Path],
    summary: dict[str, Any] | None = None,
) -> Path:
    """Mark ``stage`` done in ``folder``; call it after every output is in place."""
    data = {
        "stage": stage,
        "settings": settings,
        "inputs": hash_inputs(inputs),
        "summary": summary or {},
        "version": __version__,
    }
    return write_json(marker_path(folder, stage), data)


def _load(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _matches(data: dict[str, Any] | None, settings: str, inputs: dict[str, Path]) -> bool:
    if data is None or data.get("settings") != settings:
        return False
    return data.get("inputs") == hash_inputs(inputs)


def read(folder: Path, stage: str) -> dict[str, Any] | None:
    """The marker of a stage, or None when there is none (or it is unreadable)."""
    return _load(marker_path(folder, stage))


def is_current(folder: Path, stage: str, *, settings: str, inputs: dict[str, Path]) -> bool:
    """Done with these settings, on input files identical to the ones it read."""
    return _matches(read(folder, stage), settings, inputs)


def clear(folder: Path, stage: str) -> None:
    """Forget that a stage is done (before it starts rewriting its outputs)."""
    marker_path(folder, stage).unlink(missing_ok=True)


def previous_path(folder: Path, stage: str) -> Path:
    return folder / MARKERS / f"{stage}.json.previous"


def retire(folder: Path, stage: str) -> None:
    """Set a stage's marker aside before it runs again: no reader takes it as done any more
    (:func:`read` does not see it), but the run can still ask what it did last
    (:func:`previous`); the registry removes it once the run ends."""
    path = marker_path(folder, stage)
    if path.is_file():
        path.replace(previous_path(folder, stage))


def previous(folder: Path, stage: str) -> dict[str, Any] | None:
    """The marker the run now under way set aside (see :func:`retire`), or None."""
    return _load(previous_path(folder, stage))


def previous_is_current(
    folder: Path, stage: str, *, settings: str, inputs: dict[str, Path]
) -> bool:
    """The last run, set aside by this one, had these settings and read these very files."""
    return _matches(previous(folder, stage), settings, inputs)


def drop_previous(folder: Path, stage: str) -> None:
    previous_path(folder, stage).unlink(missing_ok=True)
