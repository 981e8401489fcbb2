"""Config dataclasses whose field docs become the CLI help, so options are documented once.

Each stage declares ``@dataclass(kw_only=True)`` config fields with :func:`option`; the CLI
builds its typer command from those fields (:func:`doppel_data.cli.stage_command`), so a flag
can't drift from the dataclass it fills.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import field
from typing import Any


def option(
    default: Any = dataclasses.MISSING,
    *,
    help: str,
    argument: bool = False,
    envvar: str | None = None,
    flag: str | None = None,
) -> Any:
    """A config field with its help text; ``argument`` makes it positional on the CLI."""
    meta = {"help": help, "argument": argument, "envvar": envvar, "flag": flag}
    if isinstance(default, list | dict | set):
        value = default
        return field(default_factory=lambda: type(value)(value), metadata=meta)
    return field(default=default, metadata=meta)


def fingerprint(config: Any, *, keys: tuple[str, ...] | None = None) -> str:
    """A stable hash of (some of) a config's fields: markers record it to detect changes."""
    data = dataclasses.asdict(config)
    if keys is not None:
        data = {k: data[k] for k in keys}
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
