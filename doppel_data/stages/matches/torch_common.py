"""What the torch matchers share: importing torch, the device, checkpoints, precision.

torch and kornia are imported here only when a torch matcher is built: the base install
(``pip install doppel-data``) never loads them; ``pip install 'doppel-data[loftr]'`` brings
them.
"""

from __future__ import annotations

import contextlib
import hashlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from doppel_data.errors import UsageError

PRECISIONS = ("fp32", "fp16", "bf16")


def torch_module(matcher: str) -> Any:
    try:
        import kornia.feature  # noqa: F401
        import torch
    except ImportError:
        raise UsageError(
            f"--matcher {matcher} needs torch and kornia: pip install 'doppel-data[loftr]'"
        ) from None
    return torch


def device_of(name: str) -> str:
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UsageError("--device cuda: torch sees no CUDA device here; use --device cpu")
    return name


def weights_digest(state: dict[str, Any]) -> str:
    """sha1 of the tensors a model holds (names, dtypes, shapes, bytes): the same weights in
    either checkpoint layout, or saved again, key the same cached matches."""
    import torch

    h = hashlib.sha1()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def read_checkpoint(path: Path | None, flag: str, what: str) -> dict[str, Any]:
    """The tensors of a checkpoint file, whichever wrapper it uses (``state_dict``,
    ``extractor``, ``model``, or none)."""
    import torch

    if path is None:
        raise UsageError(f"{flag} PATH is needed: {what}. Nothing is downloaded.")
    if not path.is_file():
        raise UsageError(f"{flag} {path}: no such file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a pickle error, a zip error: not a checkpoint
        raise UsageError(f"{flag} {path}: not a torch checkpoint ({e})") from None
    if not isinstance(state, dict):
        raise UsageError(f"{flag} {path}: not a state dict of tensors")
    for wrapper in ("state_dict", "extractor", "model"):
        if isinstance(state.get(wrapper), dict):
            state = state[wrapper]
    return dict(state)


def load_into(model: Any, state: dict[str, Any], flag: str, path: Path | None, what: str) -> None:
    """Load ``state`` (strict): weights of another model or feature type are refused."""
    try:
        model.load_state_dict(state, strict=True)
    except (RuntimeError, TypeError, ValueError) as e:
        first = str(e).strip().splitlines()
        detail = " ".join(first[1:3]).strip()[:300] if len(first) > 1 else first[0][:300]
        raise UsageError(f"{flag} {path}: not {what} ({detail})") from None


def check_precision(precision: str, device: str) -> None:
    import torch

    if precision == "bf16" and device.startswith("cuda") and not torch.cuda.is_bf16_supported():
        raise UsageError("--precision bf16: this GPU has no bfloat16; use fp16 or fp32")


@contextlib.contextmanager
def autocast(precision: str, device: str) -> Iterator[None]:
    """Inference mode, in mixed precision unless fp32 (matmuls in fp16/bf16)."""
    import torch

    with torch.inference_mode():
        if precision == "fp32":
            yield
            return
        dtype = torch.float16 if precision == "fp16" else torch.bfloat16
        with torch.autocast(device_type=device.split(":")[0], dtype=dtype):
            yield
