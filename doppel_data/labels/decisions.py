"""A person's decisions on flagged images and doubtful pairs: ``SCENE_DIR/review.parquet``.

``doppel-data review`` (its page and ``--import``) is the one writer. One row per decided item
holds its latest decision, when it was taken and the label it had before; undoing a decision
removes its row. Every later stage honours the file through :func:`read`:

- mine-pairs: a moved image carries its new direction, so its pairs are relabelled (nothing is
  matched again); a dropped image or pair is left out of ``pairs.parquet``; a pair judged
  ``wrong`` gets the other label;
- the mislabel filter: it judges on the reviewed directions, and an image the reviewer kept is not
  flagged again;
- split: its card counts what the reviews changed; validate checks the manifests agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa

from doppel_data.scene.files import read_checked, write_table
from doppel_data.scene.folder import Scene

if TYPE_CHECKING:  # split reads decisions of every scene; pandas only where one has some
    import pandas as pd

IMAGE_DECISIONS = ("keep", "move", "drop")
PAIR_DECISIONS = ("correct", "wrong", "drop")
SCHEMA = pa.schema(
    [
        ("scene", pa.string()),
        ("kind", pa.string()),  # image | pair
        ("image_id", pa.string()),  # kind image
        ("image_a", pa.string()),  # kind pair (a < b)
        ("image_b", pa.string()),
        ("decision", pa.string()),  # keep | move | drop ; correct | wrong | drop
        ("direction", pa.string()),  # move: the new direction
        ("previous", pa.string()),  # the image's direction, or the pair's label, before
        ("decided_at", pa.string()),  # ISO 8601, UTC
    ]
)
CSV_COLUMNS = ["scene", "kind", "image_id", "image_a", "image_b", "decision", "direction"]


def path(scene: Scene) -> Path:
    return scene.review


def read_frame(scene: Scene) -> pd.DataFrame:
    """The scene's decisions (an empty table when nobody reviewed it)."""
    import pandas as pd

    if not path(scene).is_file():
        return pd.DataFrame({f.name: pd.Series(dtype=object) for f in SCHEMA})
    return read_checked(path(scene), SCHEMA, hint=f"run doppel-data review {scene.root.parent}")


def write_frame(scene: Scene, frame: pd.DataFrame) -> None:
    """Atomically: a killed server leaves the last complete file."""
    rows = frame[SCHEMA.names].astype(object).where(frame[SCHEMA.names].notna(), None)
    write_table(pa.Table.from_pandas(rows, SCHEMA, preserve_index=False), path(scene))


@dataclass(kw_only=True)
class Reviews:
    """A scene's decisions, as the stages use them."""

    moved: dict[str, str] = field(default_factory=dict)  # image id -> new direction
    kept: set[str] = field(default_factory=set)
    dropped_images: set[str] = field(default_factory=set)
    dropped_pairs: set[tuple[str, str]] = field(default_factory=set)
    wrong_pairs: set[tuple[str, str]] = field(default_factory=set)
    correct_pairs: set[tuple[str, str]] = field(default_factory=set)

    def counts(self) -> dict[str, int]:
        return {
            "moved_images": len(self.moved),
            "kept_images": len(self.kept),
            "dropped_images": len(self.dropped_images),
            "dropped_pairs": len(self.dropped_pairs),
            "relabelled_pairs": len(self.wrong_pairs),
            "confirmed_pairs": len(self.correct_pairs),
        }


def read(scene: Scene) -> Reviews:
    out = Reviews()
    if not path(scene).is_file():
        return out
    frame = read_frame(scene)
    for r in frame.itertuples(index=False):
        if r.kind == "image":
            if r.decision == "move":
                out.moved[r.image_id] = r.direction
            elif r.decision == "keep":
                out.kept.add(r.image_id)
            elif r.decision == "drop":
                out.dropped_images.add(r.image_id)
        elif r.kind == "pair":
            sets = {
                "drop": out.dropped_pairs,
                "wrong": out.wrong_pairs,
                "correct": out.correct_pairs,
            }
            sets[r.decision].add((r.image_a, r.image_b))
    return out


def apply_images(images: pd.DataFrame, reviews: Reviews) -> pd.DataFrame:
    """Moved images take their new direction; dropped images leave."""
    out = images[~images["image_id"].isin(reviews.dropped_images)].copy()
    if reviews.moved:
        new = out["image_id"].map(reviews.moved)
        out["direction"] = new.where(new.notna(), out["direction"])
    return out


def apply_pairs(pairs: pd.DataFrame, reviews: Reviews) -> pd.DataFrame:
    """Of pairs built from :func:`apply_images`' table (so moved images are relabelled and
    dropped ones gone already): dropped pairs leave, pairs judged wrong get the other label."""
    import pandas as pd

    if not (reviews.dropped_pairs or reviews.wrong_pairs):
        return pairs
    keys = list(zip(pairs["image_a"], pairs["image_b"], strict=True))
    out = pairs[[k not in reviews.dropped_pairs for k in keys]].copy()
    kept = zip(out["image_a"], out["image_b"], strict=True)
    wrong = pd.Series([k in reviews.wrong_pairs for k in kept], index=out.index)
    wrong &= out["label"].notna()
    out.loc[wrong, "label"] = 1 - out.loc[wrong, "label"]
    return out
