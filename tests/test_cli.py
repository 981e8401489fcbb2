"""The command line: options checked before any work."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import (
    cli,
    refused,
)


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["crawl", "X", "--api-url", "ftp://example.org/w/api.php", "--out", "o"], ["ftp://"]),
        (["crawl", "X", "--api-url", "not a url", "--out", "o"], ["not a url"]),
        (["crawl", "X", "--timeout", "0", "--out", "o"], ["--timeout 0"]),
        (["crawl", "X", "--retries", "-1", "--out", "o"], ["--retries -1"]),
        (["split", "--scenes", "s", "--max-pairs", "-1", "--out", "o"], ["--max-pairs -1"]),
        (["synth", "--width", "1", "--out", "o"], ["--width 1"]),
        (["build", "--executor", "slurm", "--out", "o"], ["--executor slurm"]),
    ],
)
def test_option_out_of_range(tmp_path: Path, args: list[str], names: list[str]) -> None:
    refused(cli(*args, cwd=tmp_path), 2, *names)
    assert list(tmp_path.iterdir()) == []
