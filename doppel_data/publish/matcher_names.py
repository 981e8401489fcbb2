"""The matchers ``doppel-data matches --matcher`` knows, by name: adding one is one module.

A matcher module holds a class built as ``Class(config)`` that satisfies
:class:`doppel_data.stages.matches.base.Matcher`. Entries name it by import path, so listing the
matchers (the CLI's help, ``export --matches``) loads neither torch nor kornia, and a library
module can name them without importing the ``matches`` stage.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, kw_only=True)
class Entry:
    name: str
    target: str  # "module:Class"
    torch: bool  # runs on torch (a device, --batch, --precision)
    help: str


MATCHERS: dict[str, Entry] = {
    e.name: e
    for e in (
        Entry(
            name="loftr",
            target="doppel_data.stages.matches.loftr:LoFTRMatcher",
            torch=True,
            help="LoFTR, the paper's matcher (kornia; --weights: its outdoor checkpoint)",
        ),
        Entry(
            name="lightglue",
            target="doppel_data.stages.matches.lightglue:LightGlueMatcher",
            torch=True,
            help="LightGlue (kornia) on the scene database's SIFT features (--features sift) "
            "or on DISK features (--features disk); --weights: its checkpoint",
        ),
        Entry(
            name="colmap",
            target="doppel_data.stages.matches.colmap:ColmapMatcher",
            torch=False,
            help="the scene's own COLMAP SIFT matches, verified ones confident; no weights",
        ),
    )
}


def build(config: Any) -> Any:
    """The matcher a ``MatchesConfig`` names, its weights loaded (a bad file is one line,
    exit 2): a :class:`doppel_data.stages.matches.base.Matcher`."""
    module, cls = MATCHERS[config.matcher].target.split(":")
    return getattr(importlib.import_module(module), cls)(config)
