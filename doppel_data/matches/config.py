"""Settings of ``doppel-data matches`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option

WEIGHTS_HELP = (
    "LoFTR outdoor weights: the official checkpoint (outdoor_ds.ckpt, {'state_dict': ...}; "
    "linked from the LoFTR and Doppelgangers READMEs) or kornia's own. Nothing is downloaded."
)


@dataclass(kw_only=True)
class MatchesConfig:
    """Which matcher, on which device, cached where."""

    manifest_dir: Path = option(help="A folder written by `doppel-data split`.", argument=True)
    matcher: str = option(
        "loftr",
        choices=("loftr", "colmap"),
        help="loftr (the paper's matcher; needs --weights) or colmap (the scene's own SIFT "
        "matches, verified ones marked confident; no weights).",
    )
    weights: Path | None = option(None, help=WEIGHTS_HELP)
    device: str = option(
        "auto", choices=("auto", "cpu", "cuda"), key=False, help="Where LoFTR runs."
    )
    batch: int = option(4, min=1, key=False, help="LoFTR pairs per forward pass.")
    executor: str = option(
        "local",
        choices=("local", "ray"),
        key=False,
        help="local (one process per CUDA device, or this process) or ray (tasks of --chunk "
        "pairs, each asking for a GPU with --device cuda).",
    )
    address: str | None = option(
        None, key=False, help="Ray cluster address (default: start a local one)."
    )
    chunk: int = option(256, min=1, key=False, help="Pairs per task (ray, several devices).")
    cache: Path | None = option(
        None,
        key=False,
        help="Match cache, keyed by the images' sha1 and the matcher's settings (default: "
        "SCENES/.matches beside the scenes the manifest reads), shared by every manifest.",
    )
