"""The scene folder, written down once: every stage finds a scene's files through here.

A scene folder holds what the stages of one landmark hand each other::

    images/            downloaded or imported photos (crawl, import-folder, synth)
    images.parquet     one row per file page            (crawl, import-folder, synth)
    categories.parquet the category tree                (crawl)
    colmap/database.db features and matches             (mine-pairs, flip)
    colmap/candidates-<key>.txt the pairs to match, keyed by what chose them (mine-pairs)
    pairs.parquet      one row per matched pair          (mine-pairs)
    suspicious.parquet the mislabel filter's verdicts         (mine-pairs, filter)
    review.parquet     a person's decisions              (review)
    flip/images/, flip/images.parquet, flip/pairs.parquet  mirrored negatives (flip)
    .state/            a stage's resume state            (crawl)
    .doppel/<stage>.json  done markers                    (doppel_data.scene.markers)

Image ids: ``commons:<pageid>``, ``folder:<path>``, ``synth:<...>``, ``megadepth:<scene>:<name>``;
a mirrored copy is its source's id with :data:`FLIP_SUFFIX`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from doppel_data.errors import UsageError

if TYPE_CHECKING:
    import pandas as pd

FLIP_SUFFIX = ":flip"
IMAGES_HINT = "make the scene again: crawl, import-folder or synth into"  # + the scene folder
MANIFEST_ROOTS = ("scenes", "megadepth")  # the folders under a manifest's data/
MARKERS = ".doppel"


@dataclass(frozen=True)
class Verdicts:
    """The mislabel filter's word on a scene (``suspicious.parquet``)."""

    flagged: frozenset[str]
    judged: int  # images it judged
    rule: str  # margin | paper; "" when it has not run


def flip_id(image_id: str) -> str:
    """The id of the mirrored copy of an image."""
    return image_id + FLIP_SUFFIX


def is_flip(image_id: str) -> bool:
    return image_id.endswith(FLIP_SUFFIX)


def source_id(image_id: str) -> str:
    """The image a mirrored copy was made from (the id itself when not a mirror)."""
    return image_id.removesuffix(FLIP_SUFFIX)


@dataclass(frozen=True)
class Scene:
    """Paths and readers of one scene folder."""

    root: Path

    @classmethod
    def of(cls, folder: Scene | Path | str) -> Scene:
        """A scene from a folder path (library callers pass either)."""
        return folder if isinstance(folder, Scene) else cls(Path(folder))

    @property
    def name(self) -> str:
        return self.root.name

    @property
    def images_dir(self) -> Path:
        return self.root / "images"

    @property
    def images(self) -> Path:
        return self.root / "images.parquet"

    @property
    def categories(self) -> Path:
        return self.root / "categories.parquet"

    @property
    def colmap_dir(self) -> Path:
        return self.root / "colmap"

    @property
    def database(self) -> Path:
        return self.colmap_dir / "database.db"

    @property
    def megascenes_database(self) -> Path:
        """The published database of an imported MegaScenes scene (no descriptors)."""
        return self.colmap_dir / "megascenes.db"

    @property
    def megascenes_names(self) -> Path:
        """Local path -> image name in the published database (an imported scene)."""
        return self.colmap_dir / "megascenes_names.parquet"

    @property
    def pairs(self) -> Path:
        return self.root / "pairs.parquet"

    @property
    def geo_pairs(self) -> Path:
        """Each geo-pair's distance, turn and cone overlap (geo-pairs writes it)."""
        return self.root / "geo_pairs.parquet"

    @property
    def suspicious(self) -> Path:
        return self.root / "suspicious.parquet"

    @property
    def review(self) -> Path:
        return self.root / "review.parquet"

    @property
    def flip_dir(self) -> Path:
        return self.root / "flip"

    @property
    def flip_images_dir(self) -> Path:
        return self.flip_dir / "images"

    @property
    def flip_images(self) -> Path:
        return self.flip_dir / "images.parquet"

    @property
    def flip_pairs(self) -> Path:
        return self.flip_dir / "pairs.parquet"

    @property
    def state_dir(self) -> Path:
        return self.root / ".state"

    def path(self, name: str) -> Path:
        """A file of the scene by its attribute name (``"pairs"`` -> ``pairs.parquet``)."""
        value = getattr(self, name)
        if not isinstance(value, Path):
            raise AttributeError(f"{name} is not a file of a scene folder")
        return value

    # --- readers ---------------------------------------------------------------------------
    def _read(
        self,
        path: Path,
        schema: Any,
        hint: str,
        columns: list[str] | None = None,
        arrow: bool = False,
        optional: tuple[str, ...] = (),
    ) -> Any:
        from doppel_data.scene.files import read_checked

        return read_checked(
            path,
            schema,
            hint=f"{hint} {self.root}",
            columns=columns,
            arrow=arrow,
            optional=optional,
        )

    def read_images(self) -> pd.DataFrame:
        """``images.parquet``."""
        from doppel_data.scene.schemas import IMAGES_READ

        return self._read(self.images, IMAGES_READ, IMAGES_HINT)

    def label_sources(self) -> pd.DataFrame:
        """Where each image's label came from, by image id: ``label_source``, ``direction``,
        ``direction_rule``, ``status``, ``geo_reason``, ``camera_lat`` (empty for a scene
        made before geometry labels, whose images.parquet has no label_source)."""
        import pandas as pd
        import pyarrow.parquet as pq

        cols = [
            "image_id",
            "label_source",
            "direction",
            "direction_rule",
            "status",
            "geo_reason",
            "camera_lat",
        ]
        if not self.images.is_file() or "label_source" not in pq.read_schema(self.images).names:
            return pd.DataFrame(columns=cols).set_index("image_id")
        return pq.read_table(self.images, columns=cols).to_pandas().set_index("image_id")

    def confirmed(self) -> set[str]:
        """Images whose category and geometry agree (``label_source`` both): evidence the KNN
        filter must not out-vote."""
        sources = self.label_sources()
        return set(sources.index[sources["label_source"] == "both"])

    def conflicts(self) -> dict[str, str]:
        """Images whose category and geometry disagree -> what each said (for review)."""
        sources = self.label_sources()
        rows = sources[sources["label_source"] == "conflict"]
        return dict(zip(rows.index, rows["direction_rule"].fillna("conflict"), strict=True))

    def verdicts(self) -> Verdicts:
        """What the mislabel filter said of the scene (nothing when it has not run here)."""
        from doppel_data.scene.schemas import SUSPICIOUS

        if not self.suspicious.is_file():
            return Verdicts(frozenset(), 0, "")
        suspicious = self._read(
            self.suspicious,
            SUSPICIOUS,
            "run doppel-data filter",
            columns=["image_id", "flagged"],
            arrow=True,
            optional=("rule",),
        )
        flagged = suspicious.filter(suspicious["flagged"])["image_id"].to_pylist()
        if not len(suspicious):
            return Verdicts(frozenset(), 0, "")
        # written before the rule column: the paper's rule, the only one then
        rule = suspicious["rule"][0].as_py() if "rule" in suspicious.column_names else "paper"
        return Verdicts(frozenset(flagged), len(suspicious), rule)

    def flagged(self) -> set[str]:
        """Images the mislabel filter flagged (none when the filter has not run here)."""
        return set(self.verdicts().flagged)

    def read_pairs(self, path: Path | None = None) -> pd.DataFrame:
        """A pairs file with ``suspicious`` joined from the filter's own file: pairs touching a
        flagged image (or a mirror of one). The filter writes only ``suspicious.parquet``."""
        from doppel_data.scene.schemas import PAIRS

        path = path or self.pairs
        hint = "run doppel-data flip" if path == self.flip_pairs else "run doppel-data mine-pairs"
        pairs = self._read(path, PAIRS, hint)
        bad = self.flagged()
        bad |= {flip_id(i) for i in bad}
        pairs["suspicious"] = pairs["image_a"].isin(bad) | pairs["image_b"].isin(bad)
        return pairs

    def read_pair_graph(self) -> Any:
        """What the mislabel filter reads of ``pairs.parquet``, as an arrow table (no pandas
        strings): the two image ids, the verified matches and the verdict, and where the
        inliers fall when mine-pairs wrote it (``PAIR_EVIDENCE``)."""
        from doppel_data.scene.schemas import PAIR_EVIDENCE, PAIRS

        cols = ["image_a", "image_b", "n_inliers", "verified"]
        return self._read(
            self.pairs,
            PAIRS,
            "run doppel-data mine-pairs",
            columns=cols,
            arrow=True,
            optional=tuple(PAIR_EVIDENCE.names),
        )


def manifest_path(root: str, scene: str, local_path: Any) -> Any:
    """A manifest's image path, relative to its dataset root: ``<root>/<scene>/<local>``
    (``local_path`` may be a pandas Series of paths: the result is one too)."""
    return root + "/" + scene + "/" + local_path


def parse_manifest_path(path: str) -> tuple[str, str, str]:
    """``(root, scene, local path)`` of a manifest's image path; a path that could leave the
    dataset root (``..``, absolute, an unknown root, a scene that is no folder name) is a
    UsageError."""
    from doppel_data.scene.paths import relative, scene_name

    where = "manifest path"
    parts = relative(path, where=where).parts
    if len(parts) < 3 or parts[0] not in MANIFEST_ROOTS:
        raise UsageError(f"{where} {path!r}: expected <scenes|megadepth>/<scene>/<file>")
    scene_name(parts[1], where=f"{where} {path!r}: scene")
    return parts[0], parts[1], "/".join(parts[2:])


# what split reads from each scene folder of its inputs (besides the markers it checks)
SPLIT_INPUTS = ("images", "pairs", "suspicious", "review", "flip_images", "flip_pairs")


def split_inputs(roots: dict[str, Path | None]) -> dict[str, Path]:
    """Every file split reads from its input folders (the scenes, MegaDepth's), by
    ``<root name>/<scene>/<file>``: each scene's done markers and its ``SPLIT_INPUTS``,
    present or not. Listed once: split's card records their sha256, and a build keys its
    last steps (split, validate, report) on them."""
    out: dict[str, Path] = {}
    for name, root in roots.items():
        if root is None or not root.is_dir():
            continue
        for folder in sorted(p for p in root.iterdir() if p.is_dir() and p.name[0] != "."):
            scene = Scene(folder)
            files = sorted((folder / MARKERS).glob("*.json"))
            files += [scene.path(attr) for attr in SPLIT_INPUTS]
            for path in files:
                out[f"{name}/{path.relative_to(root).as_posix()}"] = path
    return out
