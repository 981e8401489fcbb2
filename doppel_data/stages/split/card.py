"""``card.json`` and the README dataset card of a manifest folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa

from doppel_data.config import key_fields
from doppel_data.labels import decisions
from doppel_data.publish import croissant
from doppel_data.publish.manifest import TEST, TRAIN, TRAIN_FLIP, TRAIN_MEGADEPTH, set_counts
from doppel_data.scene.checksums import sha256_file
from doppel_data.scene.files import write_bytes_atomic, write_json
from doppel_data.scene.folder import Scene, split_inputs
from doppel_data.stages.split.noise import label_noise

PAPER = {TEST: 4660, TRAIN: 73_000, TRAIN_FLIP: 92_000, TRAIN_MEGADEPTH: 57_000}


def _hash_inputs(config) -> dict[str, str]:
    """sha256 of every input file the split read (:func:`split_inputs`, the list a build
    keys on too), by path relative to its root; and of the landmark list."""
    files = split_inputs({"scenes": config.scenes, "megadepth": config.megadepth})
    out = {key: sha256_file(path) for key, path in files.items() if path.is_file()}
    out["landmarks"] = sha256_file(config.landmarks)
    return out


def review_counts(scenes_dir: Path) -> dict[str, Any]:
    """What people's reviews changed, per scene with a review.parquet and in total."""
    per_scene: dict[str, dict[str, int]] = {}
    for folder in sorted(p for p in scenes_dir.iterdir() if (p / "review.parquet").is_file()):
        per_scene[folder.name] = decisions.read(Scene(folder)).counts()
    total = {k: sum(c[k] for c in per_scene.values()) for k in decisions.Reviews().counts()}
    return {"total": total, "per_scene": per_scene}


def publish_fields(config, out_dir: Path) -> dict[str, Any]:
    """What the Croissant and Hugging Face cards say of the dataset (exports read it here)."""
    creators = [c.strip() for c in config.creator.split(",") if c.strip()]
    return {
        "name": config.name or out_dir.resolve().name,
        "creators": creators,
        "description": croissant.DESCRIPTION,
    }


def write_card(
    out_dir: Path,
    tables: dict[str, pa.Table],
    config,
    version: str,
    licenses: dict[str, Any],
    flagged: dict[str, dict[str, Any]],
) -> None:
    counts = {s: set_counts(table) for s, table in tables.items()}
    # what decides the sets: not where this machine keeps its caches
    params = {k: str(v) if isinstance(v, Path) else v for k, v in key_fields(config).items()}
    review = review_counts(config.scenes)
    publish = publish_fields(config, out_dir)
    card = {
        "version": version,
        "counts": counts,
        "parameters": params,
        "seed": config.seed,
        "dataset_root": "data",
        "inputs": _hash_inputs(config),
        "review": review,
        "licenses": licenses,
        # scenes the mislabel filter took pairs from: flagged images, pairs left out and kept
        "flagged": flagged,
        # the wrong labels each set is estimated to hold, per set and scene (docs/mine.md)
        "label_noise": label_noise(tables, config.scenes),
        "publish": publish,
    }
    write_json(out_dir / "card.json", card)
    metadata = croissant.describe(
        out_dir,
        {s: f"{s}.parquet" for s in tables},
        name=publish["name"],
        description=publish["description"],
        licenses=licenses["images_by_license"],
        creators=publish["creators"],
        version=version,
    )
    croissant.write(out_dir, metadata)
    lines = [
        "# Doppelgangers-style pair dataset",
        "",
        f"Made by doppel-data {version} (`doppel-data split`, seed {config.seed}).",
        "",
        "| set | pairs | positives | negatives | scenes | paper (about) |",
        "|---|---|---|---|---|---|",
    ]
    for s, c in counts.items():
        lines.append(
            f"| {s} | {c['pairs']:,} | {c['positives']:,} | {c['negatives']:,} | "
            f"{c['scenes']} | {PAPER[s]:,} |"
        )
    lines += [
        "",
        "Files: `train.parquet` (natural pairs of training scenes with natural negatives),",
        "`train_flip.parquet` (mirrored negatives of every training scene and the positives",
        "they were made from), `train_megadepth.parquet`, `test.parquet` (natural pairs only,",
        "balanced per scene). Image paths are relative to `data/` in this folder.",
        "Every image keeps its license, author and source URL in its scene's `images.parquet`.",
        "Read them with `doppel_data.read_manifest(folder, set)`; `croissant.json` describes",
        'them in MLCommons Croissant (`mlcroissant.Dataset(jsonld="croissant.json")`).',
        "",
        "Changed by review (`doppel-data review`): "
        + ", ".join(f"{v:,} {k.replace('_', ' ')}" for k, v in review["total"].items())
        + ".",
    ]
    lines += [
        "",
        f"Licenses (allowed: {', '.join(licenses['allowed'])}):",
        "",
        "| license | images |",
        "|---|---|",
    ]
    lines += [f"| {k} | {v:,} |" for k, v in licenses["images_by_license"].items()]
    if licenses["refused"]:
        lines += [
            "",
            "Left out by the license rule: "
            + ", ".join(f"{v:,} ({k})" for k, v in licenses["refused"].items())
            + ".",
        ]
    write_bytes_atomic(out_dir / "README.md", ("\n".join(lines) + "\n").encode())
