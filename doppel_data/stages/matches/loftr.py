"""LoFTR (kornia's implementation, the paper's outdoor weights from a file) on batches of pairs."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from doppel_data.config import digest
from doppel_data.images.frame import DIVISOR, LONG_EDGE, prepare
from doppel_data.stages.matches import torch_common as tc
from doppel_data.stages.matches.base import image_path
from doppel_data.stages.matches.config import WEIGHTS_HELP, MatchesConfig


class LoFTRMatcher:
    """One model on one device; ``match`` gives the official dicts of a batch of rows."""

    name = "loftr"

    def __init__(self, config: MatchesConfig) -> None:
        torch = tc.torch_module(self.name)
        from kornia.feature import LoFTR

        self.torch, self.config = torch, config
        self.device = tc.device_of(config.device)
        tc.check_precision(config.precision, self.device)
        self.batch = config.batch
        state = tc.read_checkpoint(config.weights, "--weights", f"LoFTR. {WEIGHTS_HELP}")
        state = {k.removeprefix("matcher."): v for k, v in state.items()}
        self.model = LoFTR(pretrained=None)
        tc.load_into(self.model, state, "--weights", config.weights, "LoFTR weights")
        self.digest = tc.weights_digest(self.model.state_dict())
        self.model = self.model.eval().to(self.device)
        key = {"matcher": "loftr", "weights": self.digest, "frame": [LONG_EDGE, DIVISOR]}
        if config.precision != "fp32":  # fp32 keys stay those of the caches made before
            key["precision"] = config.precision
        self._fp = digest(key)

    def fingerprint(self, path_a: str) -> str:
        return self._fp

    def match(self, rows: pd.DataFrame) -> list[dict[str, np.ndarray]]:
        """Matches of each row (all frames are the same padded square, so one batch)."""
        m = self.config.manifest_dir
        a = [prepare(image_path(m, p)) for p in rows["path_a"]]
        b = [prepare(image_path(m, p)) for p in rows["path_b"]]

        def stack(items: list[tuple[np.ndarray, np.ndarray]], i: int) -> Any:
            return self.torch.from_numpy(np.stack([x[i] for x in items])).to(self.device)

        batch = {
            "image0": stack(a, 0),
            "image1": stack(b, 0),
            "mask0": stack(a, 1),
            "mask1": stack(b, 1),
        }
        with tc.autocast(self.config.precision, self.device):
            out = self.model(batch)
        ids = out["batch_indexes"].cpu().numpy()
        k0, k1 = out["keypoints0"].float().cpu().numpy(), out["keypoints1"].float().cpu().numpy()
        conf = out["confidence"].float().cpu().numpy()
        return [
            {"kpt0": k0[ids == i], "kpt1": k1[ids == i], "conf": conf[ids == i]}
            for i in range(len(rows))
        ]
