"""The stage registry: the table of stages (:mod:`.stages`) and the one way they run
(:mod:`.lifecycle`). Every command, the build and its backends go through it; it alone
locks folders and writes done markers (``tests/test_architecture.py``)."""

from doppel_data.registry.lifecycle import (
    Made,
    Parts,
    call,
    complete,
    inputs_of,
    reachable,
    require,
    require_pairs,
    source_folder,
    up_to_date,
    written_folder,
)
from doppel_data.registry.stages import PAIR_MAKERS, REGISTRY, STAGES, Stage, get
from doppel_data.registry.swap import discard as discard_swap
from doppel_data.registry.swap import finish as finish_swap
from doppel_data.registry.swap import staging, swap_in
from doppel_data.scene.folder import Scene

__all__ = [
    "PAIR_MAKERS",
    "REGISTRY",
    "STAGES",
    "Made",
    "Parts",
    "Scene",
    "Stage",
    "call",
    "complete",
    "discard_swap",
    "finish_swap",
    "get",
    "inputs_of",
    "reachable",
    "require",
    "require_pairs",
    "source_folder",
    "staging",
    "swap_in",
    "up_to_date",
    "written_folder",
]
