"""Match files per second, and each learned matcher against a bare kornia loop.

    python benchmarks/matches.py [--pairs 2] [--lightglue-pairs 8] [--batch 1] [--device cpu]

Makes a small synth dataset and splits it. Then, as whole processes (start-up and model load
included), side by side in this one run:
- ``doppel-data matches --matcher loftr`` against a bare loop: a script that imports torch,
  kornia, numpy and Pillow only, builds the same frames (1024 padded square, its mask) and
  runs kornia's LoFTR on the same pairs in the same batches;
- ``doppel-data matches --matcher lightglue`` (SIFT from the scene databases) against a bare
  loop that reads the same SIFT rows with sqlite3 and runs kornia's LightGlue.
Both sides use the same random weights (the speed is that of real weights; the matches are
not). Prints seconds, pairs/s and the ratio command / bare loop; and the COLMAP matcher's
pairs/s.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doppel_data import registry
from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.sources import synth
from doppel_data.stages.split.config import SplitConfig

RUNS = 3  # of each side, alternating (--runs)

BARE_LOFTR = r"""
import sys, numpy as np, torch
from PIL import Image
from kornia.feature import LoFTR
pairs, weights, batch, device = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
model = LoFTR(pretrained=None)
model.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
model = model.eval().to(device)
def frame(path):
    im = Image.open(path).convert("L")
    s = 1024 / max(im.size)
    w, h = (max(8, round(v * s) // 8 * 8) for v in im.size)
    img = np.zeros((1, 1024, 1024), np.float32)
    img[0, :h, :w] = np.asarray(im.resize((w, h), Image.Resampling.BILINEAR), np.float32) / 255
    mask = np.zeros((1024, 1024), bool)
    mask[:h, :w] = True
    return img, mask
rows = [line.split("\t") for line in open(pairs).read().splitlines()]
for i in range(0, len(rows), batch):
    chunk = rows[i:i + batch]
    a, b = [frame(r[0]) for r in chunk], [frame(r[1]) for r in chunk]
    st = lambda xs, k: torch.from_numpy(np.stack([x[k] for x in xs])).to(device)
    with torch.inference_mode():
        out = model({"image0": st(a, 0), "image1": st(b, 0), "mask0": st(a, 1), "mask1": st(b, 1)})
    for j in range(len(chunk)):
        sel = (out["batch_indexes"] == j).cpu().numpy()
        np.save(f"{pairs}.{i + j}.npy", {"kpt0": out["keypoints0"].cpu().numpy()[sel],
                "kpt1": out["keypoints1"].cpu().numpy()[sel],
                "conf": out["confidence"].cpu().numpy()[sel]}, allow_pickle=True)
"""

BARE_LIGHTGLUE = r"""
import sqlite3, sys, numpy as np, torch
from PIL import Image
from kornia.feature import LightGlue
pairs, weights, device = sys.argv[1], sys.argv[2], sys.argv[3]
model = LightGlue(features=None, input_dim=128, add_scale_ori=True)
model.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
model = model.eval().to(device)
def sift(db, image, name):
    con = sqlite3.connect(db)
    (iid,), = con.execute("SELECT image_id FROM images WHERE name = ?", (name,))
    q = "SELECT rows, cols, data FROM {} WHERE image_id = ?"
    n, c, blob = con.execute(q.format("keypoints"), (iid,)).fetchone()
    kp = np.frombuffer(blob, np.float32).reshape(n, c)
    n, c, blob = con.execute(q.format("descriptors"), (iid,)).fetchone()
    d = np.frombuffer(blob, np.uint8).reshape(n, c).astype(np.float32) / 512
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-8
    scale = np.sqrt(np.abs(kp[:, 2] * kp[:, 5] - kp[:, 3] * kp[:, 4]))
    ori = np.arctan2(kp[:, 4], kp[:, 2])
    keep = np.argsort(-scale, kind="stable")[:4096]
    t = lambda x: torch.from_numpy(np.ascontiguousarray(x, np.float32))[None].to(device)
    size = torch.tensor([Image.open(image).size], dtype=torch.float32).to(device)
    return {"keypoints": t(kp[keep, :2] - 0.5), "descriptors": t(d[keep]),
            "scales": t(scale[keep]), "oris": t(ori[keep]), "image_size": size}
rows = [line.split("\t") for line in open(pairs).read().splitlines()]
for i, (a, b, db, na, nb) in enumerate(rows):
    with torch.inference_mode():
        out = model({"image0": sift(db, a, na), "image1": sift(db, b, nb)})
    m = out["matches"][0].cpu().numpy()
    conf = out["scores"][0].cpu().numpy()
    np.save(f"{pairs}.{i}.npy", {"matches": m, "conf": conf}, allow_pickle=True)
"""


def dataset(root: Path, pairs: int) -> Path:
    """A manifest of ``pairs`` test pairs of one synth scene (made and mined once)."""
    scenes = root / "scenes"
    if not scenes.is_dir():
        scene = registry.call(
            "synth", synth.SynthConfig(scene="a", seed=1, views=6, difficulty=0.0), scenes
        )
        registry.call("mine-pairs", mine.MineConfig(max_num_features=2048), scene)
    lm = root / "lm.csv"
    lm.write_text("scene,category,split\na,synth:1,test\n")
    config = SplitConfig(scenes=scenes, landmarks=lm, test_pairs=pairs, max_pairs=0)
    return registry.call("split", config, root / f"manifest{pairs}")


def pair_list(manifest: Path, out: Path) -> int:
    """image a, image b, database, name a, name b of each test pair, tab-separated."""
    df = pd.read_parquet(manifest / "test.parquet")
    lines = []
    for a, b in zip(df["path_a"], df["path_b"], strict=True):
        pa, pb = (manifest / "data" / a).resolve(), (manifest / "data" / b).resolve()
        scene = pa.parents[1]
        db = scene / "colmap" / "database.db"
        fields = [pa, pb, db, pa.relative_to(scene), pb.relative_to(scene)]
        lines.append("\t".join(map(str, fields)))
    out.write_text("\n".join(lines) + "\n")
    return len(lines)


def timed(args: list[str]) -> float:
    t = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"{' '.join(args[:4])} ... failed:\n{proc.stderr[-3000:]}")
    return time.perf_counter() - t


def side_by_side(name: str, ours: list[str], bare: list[str], n: int, root: Path) -> None:
    """Bare, ours, bare, ours: the machine's drift falls on both sides. Each of our runs has
    a cache of its own, empty, so that it computes every pair."""
    times: dict[str, list[float]] = {"bare": [], "ours": []}
    for side, cmd in [("bare", bare), ("ours", ours)] * RUNS:
        if side == "ours":
            cache = root / f"cache-{name.split()[0]}-{len(times['ours'])}"
            cmd = [*cmd, "--cache", str(cache)]
        times[side].append(timed(cmd))
    b, o = min(times["bare"]), min(times["ours"])
    print(
        f"{name}: doppel-data matches {o:.1f} s ({n / o:.2f} pairs/s), bare kornia loop "
        f"{b:.1f} s ({n / b:.2f} pairs/s): {o / b:.3f}x (best of {RUNS} each, {n} pairs, "
        "model load included; runs: bare "
        + ", ".join(f"{x:.1f}" for x in times["bare"])
        + " s, ours "
        + ", ".join(f"{x:.1f}" for x in times["ours"])
        + " s)",
        flush=True,
    )


def lightglue(cli: list[str], m: Path, root: Path, args: argparse.Namespace) -> None:
    t = time.perf_counter()
    subprocess.run(
        [*cli, str(m), "--matcher", "colmap", "--cache", str(root / "c")],
        check=True,
        capture_output=True,
    )
    n = pair_list(m, root / "lg_pairs.txt")
    print(f"colmap: {n / (time.perf_counter() - t):.1f} pairs/s (whole command)")
    side_by_side(
        "lightglue (sift)",
        [
            *cli,
            str(m),
            "--matcher",
            "lightglue",
            "--weights",
            str(root / "lightglue.pt"),
            "--device",
            args.device,
        ],
        [
            sys.executable,
            str(root / "lightglue.py"),
            str(root / "lg_pairs.txt"),
            str(root / "lightglue.pt"),
            args.device,
        ],
        n,
        root,
    )


def loftr(cli: list[str], root: Path, args: argparse.Namespace) -> None:
    m = dataset(root, args.pairs)
    n = pair_list(m, root / "loftr_pairs.txt")
    side_by_side(
        f"loftr (--batch {args.batch})",
        [
            *cli,
            str(m),
            "--matcher",
            "loftr",
            "--weights",
            str(root / "loftr.pt"),
            "--device",
            args.device,
            "--batch",
            str(args.batch),
        ],
        [
            sys.executable,
            str(root / "loftr.py"),
            str(root / "loftr_pairs.txt"),
            str(root / "loftr.pt"),
            str(args.batch),
            args.device,
        ],
        n,
        root,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=2, help="LoFTR pairs (about 1 min each)")
    parser.add_argument("--lightglue-pairs", type=int, default=8)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--only", choices=("lightglue", "loftr"), help="one side-by-side only")
    parser.add_argument("--runs", type=int, default=3, help="runs of each side, alternating")
    args = parser.parse_args()
    global RUNS
    RUNS = args.runs
    import kornia.feature
    import torch

    cli = [sys.executable, "-m", "doppel_data.cli", "matches"]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        torch.manual_seed(0)
        torch.save(kornia.feature.LoFTR(pretrained=None).state_dict(), root / "loftr.pt")
        lg = kornia.feature.LightGlue(features=None, input_dim=128, add_scale_ori=True)
        torch.save(lg.state_dict(), root / "lightglue.pt")
        (root / "loftr.py").write_text(BARE_LOFTR)
        (root / "lightglue.py").write_text(BARE_LIGHTGLUE)
        if args.only != "loftr":
            lightglue(cli, dataset(root, args.lightglue_pairs), root, args)
        if args.only != "lightglue":
            loftr(cli, root, args)


if __name__ == "__main__":
    main()
