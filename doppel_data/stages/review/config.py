"""Settings of ``doppel-data review`` (light: the CLI reads them for its help)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from doppel_data.config import option


@dataclass(kw_only=True)
class ReviewConfig:
    """Where the scenes are, and how the page is served or decisions moved."""

    scenes: Path = option(help="Folder of mined scene folders.", argument=True)
    port: int = option(0, min=0, max=65535, help="Port to serve on (0: a free one).", key=False)
    host: str = option(
        "127.0.0.1",
        key=False,
        help="Address to bind. Only this machine reaches the default; another address (say "
        "0.0.0.0) lets other machines in with the token URL, and prints a warning.",
    )
    pairs: int = option(
        10, min=0, help="Doubtful pairs a scene: this many hardest negatives and weakest positives."
    )
    export_csv: Path | None = option(
        None, flag="--export", help="Write every decision to this CSV and exit (no server)."
    )
    import_csv: Path | None = option(
        None, flag="--import", help="Take the decisions of this CSV and exit (no server)."
    )

    def reads_only(self) -> bool:
        """An export of the decisions writes nothing of the scenes (no lock is taken)."""
        return self.export_csv is not None
