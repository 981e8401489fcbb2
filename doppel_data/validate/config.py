"""Settings of ``doppel-data validate`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option


@dataclass(kw_only=True)
class ValidateConfig:
    """Which manifest folder to check."""

    manifest_dir: Path = option(help="A folder written by `doppel-data split`.", argument=True)
