"""The scene folder's library: one writer per folder, files as the umask says."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from tests.helpers import (
    ENV,
    cli,
    refused,
    snapshot,
)

FAST_ENV = {**os.environ, **ENV}


HOLD = """
import sys, time
from pathlib import Path
from doppel_data.scene.locks import hold
with hold(Path(sys.argv[1]), "mine-pairs"):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def hold(scene: Path, seconds: int) -> subprocess.Popen:
    """Another process holding the scene's lock for ``seconds``, once it holds it."""
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(scene), str(seconds)],
        env=FAST_ENV,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline().strip() == "held"
    return holder


def test_second_writer_is_refused_then_waits(tmp_path: Path) -> None:
    scene = tmp_path / "out" / "synth"
    # held for 6 s: the refused command must start and end inside it, on a loaded machine too
    holder = hold(scene, 6)
    before = snapshot(tmp_path)
    line = refused(cli("synth", "--out", tmp_path / "out", "--views", 2), 2, "--wait")
    assert f"pid {holder.pid} on {socket.gethostname()}" in line and "mine-pairs" in line
    assert snapshot(tmp_path) == before
    t = time.monotonic()
    proc = cli("synth", "--out", tmp_path / "out", "--views", 2, "--wait")
    assert proc.returncode == 0, proc.stderr
    assert holder.wait() == 0 and time.monotonic() - t > 0.5
    assert (scene / "images.parquet").is_file()


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path: Path) -> None:
    scene = tmp_path / "out" / "synth"
    dead = hold(scene, 60)
    dead.kill()
    dead.wait()
    from doppel_data.scene.locks import lock_path

    assert json.loads(lock_path(scene).read_text())["pid"] == dead.pid  # left behind
    proc = cli("synth", "--out", tmp_path / "out", "--views", 2)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o027, 0o640)])
def test_written_files_honour_the_umask(tmp_path: Path, umask: int, mode: int) -> None:
    assert cli("synth", "--views", 2, "--out", tmp_path, umask=umask).returncode == 0
    scene = tmp_path / "synth"
    for path in [scene / "images.parquet", *scene.glob("images/*"), *scene.glob(".doppel/*")]:
        assert path.stat().st_mode & 0o777 == mode, path


@given(
    st.text(alphabet=st.characters(blacklist_characters="/\\\x00"), min_size=1, max_size=30),
    st.text(alphabet=st.characters(blacklist_characters="/\\\x00"), min_size=1, max_size=30),
)
def test_a_bucket_photo_is_named_alike_whatever_its_prefix(subcat: str, file: str) -> None:
    """The index and a database may carry any documented prefix: one photo, one name."""
    from doppel_data.bucket.layout import name_key, photo

    assume(file not in (".", "..") and subcat not in (".", ".."))
    assume(file.strip() == file and subcat.strip() == subcat and "\r" not in file + subcat)
    sub, name = name_key(subcat), name_key(file)
    assert photo(f"commons/{subcat}/0/pictures/{file}") == (sub, name)
    assert photo(f"{subcat}/0/pictures/{file}") == (sub, name)
    assert photo(f"0/pictures/{file}") == (None, name)


@given(st.text(alphabet=st.characters(blacklist_characters="/\\\x00"), min_size=1, max_size=30))
def test_a_files_name_key_is_one_whatever_the_source_spells(file: str) -> None:
    """The index (spaces), the bucket and COLMAP (underscores), raw_metadata.json's titles
    (``File:``), in either Unicode form: one key, and the key of a key is itself."""
    import unicodedata

    from doppel_data.bucket.layout import name_key

    assume(not file.lower().startswith("file:"))
    key = name_key(file)
    assert " " not in key and name_key(key) == key
    assert name_key("File:" + file) == key == name_key(file.replace(" ", "_"))
    assert name_key(unicodedata.normalize("NFD", file)) == key
    assert key == unicodedata.normalize("NFC", key)
