"""Settings of ``doppel-data matches`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.cluster_options import ClusterOptions
from doppel_data.config import option, option_like
from doppel_data.publish.matcher_names import MATCHERS

WEIGHTS_HELP = (
    "LoFTR outdoor weights: the official checkpoint (outdoor_ds.ckpt, {'state_dict': ...}; "
    "linked from the LoFTR and Doppelgangers READMEs) or kornia's own. Nothing is downloaded."
)
LIGHTGLUE_HELP = (
    "LightGlue weights for the --features type: the official release file "
    "(sift_lightglue.pth, disk_lightglue.pth) or kornia's state dict"
)


@dataclass(kw_only=True)
class MatchesConfig(ClusterOptions):
    """Which matcher, on which device, cached where."""

    manifest_dir: Path = option(help="A folder written by `doppel-data split`.", argument=True)
    matcher: str = option(
        "loftr",
        choices=tuple(MATCHERS),
        help="; ".join(f"{e.name}: {e.help}" for e in MATCHERS.values()) + ".",
    )
    weights: Path | None = option(
        None, help=f"The matcher's weights. loftr: {WEIGHTS_HELP} lightglue: {LIGHTGLUE_HELP}."
    )
    features: str = option(
        "sift",
        choices=("sift", "disk"),
        help="lightglue: sift (the scene database's own SIFT, no second extraction) or disk "
        "(DISK run on the 1024 frame; needs --feature-weights).",
    )
    feature_weights: Path | None = option(
        None,
        help="lightglue --features disk: DISK weights (the official depth-save.pth, "
        "{'extractor': ...}, or kornia's state dict).",
    )
    max_keypoints: int = option(
        4096, min=1, help="lightglue: keypoints per image at most (SIFT: the largest scales)."
    )
    precision: str = option(
        "fp32",
        choices=("fp32", "fp16", "bf16"),
        help="loftr, lightglue: fp16 or bf16 run in mixed precision (autocast) where the "
        "device has it; the files then differ from fp32 within docs/matches.md's tolerance.",
    )
    device: str = option(
        "auto", choices=("auto", "cpu", "cuda"), key=False, help="Where a torch matcher runs."
    )
    batch: int = option(4, min=1, key=False, help="Pairs per forward pass (loftr).")
    executor: str = option_like(
        ClusterOptions,
        "executor",
        help="local (one process per CUDA device, or this process) or ray (tasks of --chunk "
        "pairs, each asking for a GPU with --device cuda).",
    )
    chunk: int = option(256, min=1, key=False, help="Pairs per task (ray, several devices).")
    cache: Path | None = option(
        None,
        key=False,
        help="Match cache, keyed by the images' sha1 and the matcher's settings (default: "
        "SCENES/.matches beside the scenes the manifest reads), shared by every manifest.",
    )
