"""LoFTR (kornia's implementation, the paper's outdoor weights from a file) on batches of pairs.

torch and kornia are imported here only: the base install (``pip install doppel-data``) never
loads them; ``pip install 'doppel-data[loftr]'`` brings them.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from doppel_data.errors import UsageError
from doppel_data.matches.config import WEIGHTS_HELP
from doppel_data.matches.frame import prepare


def weights_digest(state: dict[str, Any]) -> str:
    """sha1 of the tensors a model holds (names, dtypes, shapes, bytes): the same weights in
    either checkpoint layout, or saved again, key the same cached matches."""
    torch = _torch()
    h = hashlib.sha1()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def _torch() -> Any:
    try:
        import kornia.feature  # noqa: F401
        import torch
    except ImportError:
        raise UsageError(
            "--matcher loftr needs torch and kornia: pip install 'doppel-data[loftr]'"
        ) from None
    return torch


def device_of(name: str) -> str:
    torch = _torch()
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UsageError("--device cuda: torch sees no CUDA device here; use --device cpu")
    return name


class LoFTRMatcher:
    """One model on one device; ``match`` takes image paths, gives the official dicts."""

    def __init__(self, weights: Path | None, device: str) -> None:
        if weights is None:
            raise UsageError(f"--matcher loftr needs --weights PATH. {WEIGHTS_HELP}")
        if not weights.is_file():
            raise UsageError(f"--weights {weights}: no such file")
        torch = _torch()
        from kornia.feature import LoFTR

        self.torch, self.device = torch, device_of(device)
        self.model = LoFTR(pretrained=None)
        try:
            state = torch.load(weights, map_location="cpu", weights_only=True)
        except Exception as e:  # a pickle error, a zip error: not a checkpoint
            raise UsageError(f"--weights {weights}: not a torch checkpoint ({e})") from None
        state = state.get("state_dict", state) if isinstance(state, dict) else state
        try:
            self.model.load_state_dict(dict(state))
        except (RuntimeError, TypeError, ValueError) as e:
            raise UsageError(f"--weights {weights}: not LoFTR weights ({e})") from None
        self.digest = weights_digest(self.model.state_dict())
        self.model = self.model.eval().to(self.device)

    def match(self, pairs: list[tuple[Path, Path]]) -> list[dict[str, np.ndarray]]:
        """Matches of each pair (all frames are the same padded square, so one batch)."""
        torch = self.torch
        a = [prepare(p) for p, _ in pairs]
        b = [prepare(q) for _, q in pairs]

        def stack(items: list, i: int) -> Any:
            return torch.from_numpy(np.stack([x[i] for x in items])).to(self.device)

        batch = {"image0": stack(a, 0), "image1": stack(b, 0), "mask0": stack(a, 1),
                 "mask1": stack(b, 1)}  # fmt: skip
        with torch.inference_mode():
            out = self.model(batch)
        ids = out["batch_indexes"].cpu().numpy()
        k0, k1 = out["keypoints0"].cpu().numpy(), out["keypoints1"].cpu().numpy()
        conf = out["confidence"].cpu().numpy()
        return [{"kpt0": k0[ids == i], "kpt1": k1[ids == i], "conf": conf[ids == i]}
                for i in range(len(pairs))]  # fmt: skip
