"""Config dataclasses whose field docs become the CLI help, so options are documented once.

Each stage declares ``@dataclass(kw_only=True)`` config fields with :func:`option`; the CLI
builds its typer command from those fields (:func:`doppel_data.cli.stage_command`), so a flag
can't drift from the dataclass it fills. A field declared with ``key=False`` (a contact, a
timeout, a device) changes how a stage runs, not what it writes: it stays out of the
:func:`fingerprint` that markers and caches are keyed by.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import field
from typing import Any

from doppel_data.errors import UsageError


def option(
    default: Any = dataclasses.MISSING,
    *,
    help: str,
    argument: bool = False,
    envvar: str | None = None,
    flag: str | None = None,
    key: bool = True,
    min: float | None = None,
    max: float | None = None,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A config field with its help text; ``argument`` makes it positional on the CLI.
    ``min``, ``max`` and ``choices`` bound its value (checked by :func:`check`)."""
    meta = {
        "help": help,
        "argument": argument,
        "envvar": envvar,
        "flag": flag,
        "key": key,
        "min": min,
        "max": max,
        "choices": choices,
    }
    if isinstance(default, list | dict | set):
        value = default
        return field(default_factory=lambda: type(value)(value), metadata=meta)
    return field(default=default, metadata=meta)


def check(config: Any) -> Any:
    """Refuse values out of their declared bounds, naming the flag (one line, exit 2)."""
    for f in dataclasses.fields(config):
        value, meta = getattr(config, f.name), f.metadata
        if value is None or isinstance(value, bool):
            continue
        where = flag_name(f.name)
        if meta.get("choices") and value not in meta["choices"]:
            raise UsageError(f"{where} {value}: use {' or '.join(meta['choices'])}")
        if meta.get("min") is not None and value < meta["min"]:
            raise UsageError(f"{where} {value}: must be at least {meta['min']:g}")
        if meta.get("max") is not None and value > meta["max"]:
            raise UsageError(f"{where} {value}: must be at most {meta['max']:g}")
    if hasattr(config, "check"):  # what bounds can't say (a URL's form)
        config.check()
    return config


def flag_name(name: str) -> str:
    """The CLI flag of a config field: ``max_num_features`` -> ``--max-num-features``."""
    return "--" + name.replace("_", "-")


def key_fields(config: Any) -> dict[str, Any]:
    """The fields of a config that decide what a stage writes (``key=True``)."""
    return {
        f.name: getattr(config, f.name)
        for f in dataclasses.fields(config)
        if f.metadata.get("key", True)
    }


def fingerprint(config: Any, *, keys: tuple[str, ...] | None = None) -> str:
    """A stable hash of the key fields (or of ``keys``): markers record it to detect changes."""
    data = key_fields(config) if keys is None else {k: getattr(config, k) for k in keys}
    return digest(data)


def digest(data: Any) -> str:
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
