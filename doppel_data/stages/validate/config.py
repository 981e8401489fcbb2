"""Settings of ``doppel-data validate`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option
from doppel_data.errors import UsageError


@dataclass(kw_only=True)
class ValidateConfig:
    """Which manifest folder, or which export, to check."""

    manifest_dir: Path | None = option(
        None, help="A folder written by `doppel-data split`.", argument=True
    )
    export: Path | None = option(
        None,
        help="A folder written by `doppel-data export`: check its SHA256SUMS and that "
        "credits.csv credits every image it holds.",
    )

    def check(self) -> None:
        if self.manifest_dir is None and self.export is None:
            raise UsageError("give a manifest folder, or --export OUT, to check")
