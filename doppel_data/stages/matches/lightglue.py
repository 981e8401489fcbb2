"""LightGlue (kornia's implementation) on SIFT features from the scene's COLMAP database, or
on DISK features extracted here; weights from files, never downloaded.

``--features sift`` (the default) reads the keypoints and descriptors that ``mine-pairs``
stored: no second extraction. Descriptors become RootSIFT floats again (COLMAP stores them
times 512 as uint8), keypoints keep COLMAP's scale and orientation (LightGlue's ``sift``
weights use both) and move to pixel centres at integers, as LightGlue was trained.
``--features disk`` runs DISK on the official 1024 frame. ``conf`` is LightGlue's match
score (docs/matches.md: how its distribution differs from LoFTR's).
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from PIL import Image

from doppel_data.colmap.database import Database
from doppel_data.config import digest
from doppel_data.errors import UsageError
from doppel_data.images.frame import DIVISOR, LONG_EDGE, frame_size, to_frame
from doppel_data.stages.matches import torch_common as tc
from doppel_data.stages.matches.base import scene_file
from doppel_data.stages.matches.config import LIGHTGLUE_HELP, MatchesConfig

# kornia's presets, less the weights' name (which would make it download them)
PRESETS = {
    "sift": {"input_dim": 128, "add_scale_ori": True},
    "disk": {"input_dim": 128},
}
CACHED_IMAGES = 256  # features kept in memory: an image is in many pairs


def _renamed(state: dict[str, Any], n_layers: int) -> dict[str, Any]:
    """The official LightGlue release's keys as kornia names them."""
    state = {k.removeprefix("matcher."): v for k, v in state.items()}
    for i in range(n_layers):
        for part in ("self_attn", "cross_attn"):
            old, new = f"{part}.{i}.", f"transformers.{i}.{part}."
            state = {(new + k[len(old) :] if k.startswith(old) else k): v for k, v in state.items()}
    return state


class LightGlueMatcher:
    name = "lightglue"

    def __init__(self, config: MatchesConfig) -> None:
        torch = tc.torch_module(self.name)
        from kornia.feature import LightGlue

        if config.features not in PRESETS:
            raise UsageError(f"--features {config.features}: use sift or disk")
        self.torch, self.config, self.batch = torch, config, config.batch
        self.device = tc.device_of(config.device)
        tc.check_precision(config.precision, self.device)
        self.model = LightGlue(
            features=None, mp=config.precision != "fp32", **PRESETS[config.features]
        )
        state = tc.read_checkpoint(config.weights, "--weights", LIGHTGLUE_HELP)
        state = _renamed(state, self.model.conf.n_layers)
        for name, buffer in self.model.named_buffers():  # derived, not always saved
            state.setdefault(name, buffer)
        what = f"LightGlue weights for --features {config.features}"
        tc.load_into(self.model, state, "--weights", config.weights, what)
        key: dict[str, Any] = {
            "matcher": "lightglue",
            "features": config.features,
            "weights": tc.weights_digest(self.model.state_dict()),
            "max_keypoints": config.max_keypoints,
            "frame": [LONG_EDGE, DIVISOR],
            "precision": config.precision,
        }
        self.model = self.model.eval().to(self.device)
        self.disk: Any = self._disk(key) if config.features == "disk" else None
        self._key = key
        self._stamps: dict[Path, str] = {}
        self._features: OrderedDict[str, dict[str, Any]] = OrderedDict()

    def _disk(self, key: dict[str, Any]) -> Any:
        from kornia.feature import DISK

        disk = DISK()
        state = tc.read_checkpoint(
            self.config.feature_weights, "--feature-weights", "DISK weights for --features disk"
        )
        tc.load_into(disk, state, "--feature-weights", self.config.feature_weights, "DISK weights")
        key["disk"] = tc.weights_digest(disk.state_dict())
        return disk.eval().to(self.device)

    def fingerprint(self, path_a: str) -> str:
        if self.config.features != "sift":
            return digest(self._key)
        db = scene_file(self.config.manifest_dir, path_a)[0] / "colmap" / "database.db"
        if db not in self._stamps:  # SIFT comes from this database: its settings decide too
            self._stamps[db] = digest({**self._key, "stamp": Database(db).stamp()})
        return self._stamps[db]

    def _sift(self, path: str) -> dict[str, Any]:
        scene, name = scene_file(self.config.manifest_dir, path)
        found = Database(scene / "colmap" / "database.db").features(name)
        if found is None:
            raise UsageError(
                f"{scene.name}: {name} is not in the scene's COLMAP database; "
                f"run doppel-data mine-pairs {scene}"
            )
        kp, desc = found
        if kp.shape[1] >= 6:
            a11, a12, a21, a22 = kp[:, 2], kp[:, 3], kp[:, 4], kp[:, 5]
            scale, ori = np.sqrt(np.abs(a11 * a22 - a12 * a21)), np.arctan2(a21, a11)
        elif kp.shape[1] == 4:
            scale, ori = kp[:, 2], kp[:, 3]
        else:
            scale, ori = np.ones(len(kp), np.float32), np.zeros(len(kp), np.float32)
        keep = np.argsort(-scale, kind="stable")[: self.config.max_keypoints]
        d = desc[keep].astype(np.float32) / 512
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-8)
        with Image.open(scene / name) as im:
            size = im.size
        return {
            "xy": kp[keep, :2] - 0.5,
            "desc": d,
            "scales": scale[keep],
            "oris": ori[keep],
            "size": size,
            "out": to_frame(kp[keep, :2], *size),
        }

    def _disk_features(self, path: str) -> dict[str, Any]:
        scene, name = scene_file(self.config.manifest_dir, path)
        with Image.open(scene / name) as im:
            w, h = frame_size(*im.size)
            rgb = np.asarray(im.convert("RGB").resize((w, h), Image.Resampling.BILINEAR))
        image = self.torch.from_numpy(rgb.astype(np.float32) / 255).permute(2, 0, 1)[None]
        with tc.autocast(self.config.precision, self.device):
            f = self.disk(
                image.to(self.device), n=self.config.max_keypoints, pad_if_not_divisible=True
            )[0]
        xy = f.keypoints.float().cpu().numpy()
        return {"xy": xy, "desc": f.descriptors.float().cpu().numpy(), "size": (w, h), "out": xy}

    def features(self, path: str) -> dict[str, Any]:
        if path not in self._features:
            read = self._sift if self.config.features == "sift" else self._disk_features
            self._features[path] = read(path)
            if len(self._features) > CACHED_IMAGES:
                self._features.popitem(last=False)
        return self._features[path]

    def _input(self, f: dict[str, Any]) -> dict[str, Any]:
        torch, dev = self.torch, self.device
        data = {
            "keypoints": torch.from_numpy(np.ascontiguousarray(f["xy"], np.float32))[None],
            "descriptors": torch.from_numpy(np.ascontiguousarray(f["desc"]))[None],
            "image_size": torch.tensor([f["size"]], dtype=torch.float32),
        }
        if "scales" in f:
            data["scales"] = torch.from_numpy(np.ascontiguousarray(f["scales"], np.float32))[None]
            data["oris"] = torch.from_numpy(np.ascontiguousarray(f["oris"], np.float32))[None]
        return {k: v.to(dev) for k, v in data.items()}

    def match(self, rows: pd.DataFrame) -> list[dict[str, np.ndarray]]:
        """Pair by pair: two images' keypoint counts differ, so no padding is needed."""
        out = []
        for a, b in zip(rows["path_a"], rows["path_b"], strict=True):
            fa, fb = self.features(a), self.features(b)
            if not len(fa["xy"]) or not len(fb["xy"]):
                empty = np.zeros((0, 2), np.float32)
                out.append({"kpt0": empty, "kpt1": empty, "conf": np.zeros(0, np.float32)})
                continue
            with tc.autocast(self.config.precision, self.device):
                res = self.model({"image0": self._input(fa), "image1": self._input(fb)})
            m = res["matches"][0].cpu().numpy()
            conf = res["scores"][0].float().cpu().numpy().astype(np.float32)
            out.append(
                {
                    "kpt0": fa["out"][m[:, 0]].astype(np.float32),
                    "kpt1": fb["out"][m[:, 1]].astype(np.float32),
                    "conf": conf,
                }
            )
        return out
