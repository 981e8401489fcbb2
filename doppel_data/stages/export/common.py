"""What every export format hands back to the stage: credits rows and where each image went."""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

from doppel_data.stages.export import credits


@dataclass(kw_only=True)
class Exported:
    """The credits rows (by path inside the export) and, per set, the export path of each
    row's two images, in manifest order (the ``file_a``/``file_b`` columns)."""

    credited: dict[str, dict[str, object]] = field(default_factory=dict)
    files: dict[str, tuple[list[str], list[str]]] = field(default_factory=dict)

    def credit(
        self, catalog: credits.Catalog, path: str, manifest_path: str, image_id: str
    ) -> None:
        if path not in self.credited:
            self.credited[path] = catalog.row(path, manifest_path, image_id)


def rows_of(df: pd.DataFrame) -> list[tuple[str, str, str, str, str, str]]:
    """(path_a, image_a, abs_path_a, path_b, image_b, abs_path_b) of each row."""
    cols = ["path_a", "image_a", "abs_path_a", "path_b", "image_b", "abs_path_b"]
    return list(df[cols].itertuples(index=False, name=None))
