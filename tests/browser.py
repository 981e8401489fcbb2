"""Headless Chromium through chromedriver's W3C WebDriver API (plain HTTP: no client library)."""

from __future__ import annotations

import base64
import shutil
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
import requests

CHROME_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--window-size=1280,900",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Browser:
    def __init__(self, url: str) -> None:
        self.url = url

    def get(self, address: str) -> None:
        requests.post(f"{self.url}/url", json={"url": address}, timeout=60)

    def run(self, script: str, *args: Any) -> Any:
        answer = requests.post(
            f"{self.url}/execute/sync", json={"script": script, "args": list(args)}, timeout=60
        )
        return answer.json()["value"]

    def press(self, key: str) -> None:
        """One key, down and up, sent to the focused page as a person types it."""
        actions = [{"type": "keyDown", "value": key}, {"type": "keyUp", "value": key}]
        body = {"actions": [{"type": "key", "id": "keyboard", "actions": actions}]}
        requests.post(f"{self.url}/actions", json=body, timeout=60)

    def title(self) -> str:
        return requests.get(f"{self.url}/title", timeout=10).json()["value"]

    def screenshot(self, out: Path) -> Path:
        data = requests.get(f"{self.url}/screenshot", timeout=60).json()["value"]
        out.write_bytes(base64.b64decode(data))
        return out

    def wait(self, check: Callable[[], Any], seconds: float = 20) -> Any:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            value = check()
            if value:
                return value
            time.sleep(0.1)
        raise AssertionError(f"gave up waiting after {seconds} s")


@contextmanager
def chromium(profile: Path) -> Iterator[Browser]:
    if not (shutil.which("chromium") and shutil.which("chromedriver")):
        pytest.skip("Debian packages chromium and chromium-driver are not installed")
    port = free_port()
    driver = subprocess.Popen(
        ["chromedriver", f"--port={port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(100):
            try:
                requests.get(f"{base}/status", timeout=1)
                break
            except requests.ConnectionError:
                time.sleep(0.1)
        caps = {
            "capabilities": {
                "alwaysMatch": {
                    "browserName": "chrome",
                    "goog:chromeOptions": {
                        "binary": shutil.which("chromium"),
                        "args": [*CHROME_ARGS, f"--user-data-dir={profile}"],
                    },
                }
            }
        }
        session = requests.post(f"{base}/session", json=caps, timeout=60).json()["value"]
        url = f"{base}/session/{session['sessionId']}"
        try:
            yield Browser(url)
        finally:
            requests.delete(url, timeout=30)
    finally:
        driver.terminate()
        driver.wait(10)
