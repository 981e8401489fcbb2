"""A real MediaWiki (Debian's package) on 127.0.0.1 for the crawler's tests.

Installed into a temporary folder with SQLite, filled with maintenance scripts, served by
``php -S`` with ``router.php`` (uploads, request log, failure rules). Setup takes seconds.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import requests

MW = Path("/usr/share/mediawiki")
HERE = Path(__file__).parent


def available() -> bool:
    return (MW / "maintenance" / "install.php").is_file() and shutil.which("php") is not None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalWiki:
    """One wiki: ``install()``, fill it, ``start()``; ``api_url`` then answers."""

    def __init__(self, root: Path, *, workers: int = 1) -> None:
        self.root = root
        self.workers = workers
        self.data = root / "data"
        self.port = _free_port()
        self.server = f"http://127.0.0.1:{self.port}"
        self.api_url = f"{self.server}/api.php"
        self.settings = root / "LocalSettings.php"
        self.proc: subprocess.Popen | None = None

    @property
    def env(self) -> dict[str, str]:
        return {
            **os.environ,
            "MW_CONFIG_FILE": str(self.settings),
            "DOPPEL_WIKI_DATA": str(self.data),
            "PHP_CLI_SERVER_WORKERS": str(self.workers),
        }

    def php(self, script: str, *args: str, stdin: str | None = None) -> str:
        cmd = ["php", str(MW / "maintenance" / script), *args]
        out = subprocess.run(
            cmd, input=stdin, env=self.env, capture_output=True, text=True, timeout=600
        )
        if out.returncode != 0:
            raise RuntimeError(f"{script} failed: {out.stdout[-2000:]}\n{out.stderr[-2000:]}")
        return out.stdout

    def install(self) -> None:
        (self.data / "images").mkdir(parents=True, exist_ok=True)
        self.php(
            "install.php",
            "--dbtype",
            "sqlite",
            "--dbpath",
            str(self.data),
            "--dbname",
            "wiki",
            "--server",
            self.server,
            "--scriptpath",
            "",
            "--pass",
            "Doppel-test-pass-1",
            "--confpath",
            str(self.root),
            "DoppelTestWiki",
            "Admin",
        )
        with open(self.settings, "a") as f:
            f.write("\n" + (HERE / "settings.php").read_text().removeprefix("<?php") + "\n")

    def edit(self, title: str, text: str) -> None:
        self.php("edit.php", "--user", "Admin", "--summary", "test fixture", title, stdin=text)

    def import_images(self, folder: Path) -> None:
        """Every file in ``folder``; ``NAME.txt`` beside a file is its description page."""
        self.php(
            "importImages.php",
            "--comment-ext=txt",
            "--user=Admin",
            str(folder),
            "--extensions=jpg,jpeg,png,gif,svg,pdf,webp,tif",
        )

    def run_jobs(self) -> None:
        self.php("runJobs.php")

    def start(self) -> None:
        self.proc = subprocess.Popen(
            ["php", "-S", f"127.0.0.1:{self.port}", "-t", str(MW), str(HERE / "router.php")],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # with several workers they outlive the master: kill the group
        )
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                params = {"action": "query", "format": "json"}
                r = requests.get(self.api_url, params=params, timeout=5)
                if r.ok:
                    self.clear_log()
                    return
            except requests.ConnectionError:
                time.sleep(0.1)
        raise RuntimeError("the test wiki did not answer within 30 s")

    def stop(self) -> None:
        if self.proc:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(10)
            self.proc = None

    # --- what the tests steer and read ---------------------------------------------------
    def set_rules(self, rules: list[dict]) -> None:
        (self.data / "rules.json").write_text(json.dumps(rules))

    def set_lag(self, lag: float, times: int) -> None:
        (self.data / "lag.json").write_text(json.dumps({"lag": lag, "times": times}))

    def clear_log(self) -> None:
        (self.data / "requests.log").write_text("")

    def requests_seen(self) -> list[dict]:
        text = (self.data / "requests.log").read_text()
        return [json.loads(line) for line in text.splitlines() if line]
