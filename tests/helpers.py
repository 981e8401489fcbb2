"""What several test files share: the command run as a user runs it, and what a refusal and
an untouched folder look like."""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

from doppel_data import registry
from doppel_data.scene import markers
from doppel_data.scene.folder import Scene
from doppel_data.stages.split import runner as split

# a hundredth of every politeness wait, wide logs (no line wrapped), hubs offline (the export
# readers); a test that measures waits passes its own DOPPEL_DATA_SLEEP_SCALE
ENV = {
    "DOPPEL_DATA_SLEEP_SCALE": "0.01",
    "COLUMNS": "200",
    "HF_HUB_OFFLINE": "1",
    "HF_DATASETS_OFFLINE": "1",
}


def run_stage(name: str, config: object, target: object = None, **extra: object) -> Path:
    """A stage run in this process as every caller runs it (``registry.call``: its folder
    locked, its old marker set aside, its marker written last); what the command prints."""
    out = registry.call(name, config, target, **extra)
    assert out is not None
    return out


def command(*args: object, python: str = sys.executable) -> list[str]:
    """``doppel-data ARGS`` as a new process of ``python``."""
    return [python, "-m", "doppel_data.cli", *map(str, args)]


def _env(extra: dict[str, str] | None) -> dict[str, str]:
    return {**os.environ, **ENV, **(extra or {})}


def cli(
    *args: object,
    cwd: Path | None = None,
    env: dict[str, str] | None = None,
    timeout: float = 900,
    umask: int | None = None,
    python: str = sys.executable,
) -> subprocess.CompletedProcess[str]:
    """Run ``doppel-data ARGS`` to its end, its output captured."""
    pre = (lambda: os.umask(umask)) if umask is not None else None
    return subprocess.run(
        command(*args, python=python),
        capture_output=True,
        text=True,
        cwd=cwd,
        env=_env(env),
        timeout=timeout,
        preexec_fn=pre,
    )


def start(
    *args: object, cwd: Path | None = None, env: dict[str, str] | None = None
) -> subprocess.Popen[str]:
    """Start ``doppel-data ARGS`` in the background (to kill it, or to talk to its server)."""
    return subprocess.Popen(
        command(*args),
        cwd=cwd,
        env=_env(env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def refused(proc: subprocess.CompletedProcess[str], code: int, *names: str) -> str:
    """The one error line of a refusal, checked: exit code, no traceback, names the offender."""
    assert proc.returncode == code, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("doppel-data ") and ": error: " in ln]
    assert len(errors) == 1 and lines[-1] == errors[0], proc.stderr[-3000:]
    for name in names:
        assert name in errors[0], (name, errors[0])
    return errors[0]


def snapshot(root: Path) -> dict[str, str]:
    """Every entry under ``root`` (links not followed) -> what it is."""
    out = {}
    for path in sorted(root.rglob("*")):
        rel = str(path.relative_to(root))
        if path.is_symlink():
            out[rel] = "link:" + os.readlink(path)
        elif path.is_file():
            out[rel] = hashlib.sha1(path.read_bytes()).hexdigest()
        elif path.is_dir():
            out[rel] = "dir"
        else:
            out[rel] = "special"
    return out


def unchanged_outside(before: dict[str, str], after: dict[str, str], out: str) -> None:
    """Nothing new outside ``out``; nothing that was there (anywhere) changed or went."""
    new = [k for k in after if k not in before and not (k == out or k.startswith(out + "/"))]
    assert not new, new
    changed = [k for k, v in before.items() if after.get(k) != v]
    assert not changed, changed


def jpeg(path: Path, seed: int = 0) -> Path:
    """A small random photo."""
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(path, "JPEG")
    return path


def mark_done(scene: Scene, *stages: str) -> None:
    """Markers as if these stages had run on the files now in the scene."""
    for stage in stages:
        markers.write(scene.root, stage, settings="test", inputs=registry.inputs_of(stage, scene))


def made_before_writers_kept_hashes(scenes: Path) -> None:
    """Every scene as one made before its writers kept each file's size and dHash in
    images.parquet (mirrors included), its markers still current: split hashes its photos
    (and caches what it made)."""
    for table in [*scenes.glob("*/images.parquet"), *scenes.glob("*/flip/images.parquet")]:
        rows = pq.read_table(table).drop_columns(["local_bytes", "dhash"])
        table.unlink()
        pq.write_table(rows, table)
    for folder in sorted(p for p in scenes.iterdir() if (p / "pairs.parquet").is_file()):
        mark_done(Scene(folder), "mine-pairs", *(["flip"] if (folder / "flip").is_dir() else []))


def describe_their_files(table: Path) -> int:
    """Every ok row of an images.parquet gives its file's size and dHash (``local_bytes``,
    ``dhash``: split's leakage check trusts them, decoding nothing); how many rows."""
    from doppel_data.images.hashes import dhash

    rows = pd.read_parquet(table)
    rows = rows[rows["status"] == "ok"]
    folder = table.parent.parent if table.parent.name == "flip" else table.parent
    for rel, size, value in zip(
        rows["local_path"], rows["local_bytes"], rows["dhash"], strict=True
    ):
        assert (folder / rel).stat().st_size == size, rel
        assert value == f"{dhash(folder / rel):016x}", rel
    return len(rows)


def landmarks(path: Path, rows: list[tuple[str, str, str]]) -> Path:
    """A landmark list of ``(scene, category, split)`` rows."""
    path.write_text("scene,category,split\n" + "".join(f"{a},{b},{c}\n" for a, b, c in rows))
    return path


def rewrite_parquet(path: Path, edit) -> None:
    """Edit a parquet file through pandas, keeping strings as the stages write them."""
    table = pa.Table.from_pandas(edit(pd.read_parquet(path)), preserve_index=False)
    fields = [
        pa.field(f.name, pa.string()) if f.type == pa.large_string() else f for f in table.schema
    ]
    pq.write_table(table.cast(pa.schema(fields)), path)


def split_config(root: Path, **kw: object) -> split.SplitConfig:
    """split's options on a folder holding ``scenes/`` and ``landmarks.csv``."""
    return split.SplitConfig(scenes=root / "scenes", landmarks=root / "landmarks.csv", **kw)


@contextlib.contextmanager
def answering(status: int) -> Iterator[str]:
    """A real HTTP server on 127.0.0.1 that answers every request with ``status`` (a host
    that is there but fails); yields its base URL."""
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: object) -> None:
            pass

        def _answer(self) -> None:
            self.send_response(status)
            self.send_header("Content-Length", "0")
            self.end_headers()

        do_GET = do_HEAD = do_POST = _answer

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
