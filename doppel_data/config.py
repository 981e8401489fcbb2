"""Config dataclasses whose field docs become the CLI help, so options are documented once.

Each stage declares ``@dataclass(kw_only=True)`` config fields with :func:`option`; the CLI
builds its typer command from those fields (:func:`doppel_data.cli.stage_command`), so a flag
can't drift from the dataclass it fills. A field declared with ``key=False`` (a contact, a
timeout, a device) changes how a stage runs, not what it writes: it stays out of the
:func:`fingerprint` that markers and caches are keyed by.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import os
from collections.abc import Callable, Mapping
from dataclasses import field
from pathlib import Path
from types import UnionType
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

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


T = TypeVar("T")
Label = Callable[[str], str]  # a field's name as the user wrote it: a flag, or a TOML option


def toml_label(section: str) -> Label:
    """How a TOML option is named in an error: ``--config [mine-pairs]: max_image_size``."""
    return lambda name: f"--config [{section}]: {name}"


def make(cls: type[T], values: Mapping[str, Any], label: Label | None = None) -> T:
    """The one constructor of a stage's config, for the command line and a build's TOML alike:
    every value checked against the field's type hint, converted only where the source has no
    type of its own (a string to a path, a list to a tuple, a number to a float), then the
    bounds, then each class's own ``check`` along the MRO. A wrong value is one line naming
    the option and what it got (exit 2), before any work starts."""
    label = label or flag_name
    typed = options(cls, values, label)
    try:
        config = cls(**typed)
    except TypeError as e:  # a required option missing
        raise UsageError(f"{label(cls.__name__)}: {e}") from None
    return check(config, label)


def options(cls: type, values: Mapping[str, Any], label: Label) -> dict[str, Any]:
    """``values`` checked as options of ``cls`` (known names, types, bounds) and converted,
    without making the config: a build checks every TOML section this way before any scene
    runs, though the scene's own options (its category, its name) come later."""
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise UsageError(f"{label(unknown[0])}: unknown option")
    typed = {name: convert(hints[name], value, label(name)) for name, value in values.items()}
    for name, value in typed.items():
        _bounds(fields[name].metadata, value, label(name))
    return typed


def _bounds(meta: Mapping[str, Any], value: Any, where: str) -> None:
    if value is None or isinstance(value, bool):
        return
    if meta.get("choices") and value not in meta["choices"]:
        raise UsageError(f"{where} {value}: use {' or '.join(meta['choices'])}")
    if meta.get("min") is not None and value < meta["min"]:
        raise UsageError(f"{where} {value}: must be at least {meta['min']:g}")
    if meta.get("max") is not None and value > meta["max"]:
        raise UsageError(f"{where} {value}: must be at most {meta['max']:g}")


def option_like(base: type, name: str, **changes: Any) -> Any:
    """The option ``name`` of ``base`` again, with some of its default, help or bounds
    changed: how a class that inherits an option group (:class:`~doppel_data.web.options.
    Manners`) gives it defaults of its own without declaring it a second time."""
    found = {f.name: f for f in dataclasses.fields(base)}[name]
    meta = {**found.metadata, **{k: v for k, v in changes.items() if k != "default"}}
    return option(changes.get("default", found.default), **meta)


def check(config: T, label: Label | None = None) -> T:
    """Refuse values out of their declared bounds, naming the option (one line, exit 2), then
    run every ``check`` the config's classes declare, base classes first (what bounds can't
    say: a URL's form, --lat without --lon)."""
    label = label or flag_name
    for f in dataclasses.fields(config):  # type: ignore[arg-type]
        _bounds(f.metadata, getattr(config, f.name), label(f.name))
    for klass in reversed(type(config).__mro__):
        own = klass.__dict__.get("check")
        if callable(own):
            own(config)
    return config


KINDS = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}


def convert(hint: Any, value: Any, where: str) -> Any:
    """``value`` as the type ``hint`` says, or a UsageError naming ``where``. Values keep
    their own types: a string where an integer belongs is refused, never parsed."""
    origin, args = get_origin(hint), get_args(hint)
    if hint is Any:
        return value
    if origin in (UnionType, Union):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return convert(arg, value, where)
            except UsageError as e:
                errors.append(str(e))
        raise UsageError(errors[0])
    if origin is Literal:
        if value in args:
            return value
        raise UsageError(f"{where}: expected one of {', '.join(map(repr, args))}, got {value!r}")
    if origin in (tuple, list):
        return _sequence(origin, args, value, where)
    if origin is dict or hint is dict:
        if isinstance(value, dict):
            return dict(value)
        raise UsageError(f"{where}: expected a table, got {value!r}")
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        try:
            return value if isinstance(value, hint) else hint[value]
        except KeyError:
            names = ", ".join(m.name for m in hint)
            raise UsageError(f"{where}: expected one of {names}, got {value!r}") from None
    return _scalar(hint, value, where)


def _sequence(origin: Any, args: tuple[Any, ...], value: Any, where: str) -> Any:
    if not isinstance(value, list | tuple):
        raise UsageError(f"{where}: expected a list, got {value!r}")
    if origin is tuple and args and args[-1] is not Ellipsis:
        if len(value) != len(args):
            raise UsageError(f"{where}: expected {len(args)} values, got {list(value)!r}")
        return tuple(convert(a, v, where) for a, v in zip(args, value, strict=True))
    item = args[0] if args else Any
    return origin(convert(item, v, where) for v in value)


def _scalar(hint: Any, value: Any, where: str) -> Any:
    if hint is Path:
        if isinstance(value, str | os.PathLike):
            return Path(value)
        raise UsageError(f"{where}: expected a path, got {value!r}")
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if hint in KINDS:
        if isinstance(value, hint) and (hint is bool or not isinstance(value, bool)):
            return value
        raise UsageError(f"{where}: expected {KINDS[hint]}, got {value!r}")
    return value  # a type TOML and the CLI never give (a class the stage builds itself)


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
