"""Politeness pieces that need no server."""

from __future__ import annotations

import email.utils
import time
from pathlib import Path

import pytest

from doppel_data.errors import UsageError
from doppel_data.web.http import is_wikimedia, parse_retry_after, require_contact, user_agent
from tests.helpers import answering, cli, landmarks, refused


def test_retry_after_in_seconds_or_as_a_date() -> None:
    assert parse_retry_after("7", default=5) == 7
    assert parse_retry_after(None, default=5) == 5
    assert parse_retry_after("soon", default=5) == 5
    when = email.utils.formatdate(time.time() + 30, usegmt=True)
    assert 28 <= parse_retry_after(when, default=5) <= 31


def test_user_agent_names_tool_contact_and_library() -> None:
    ua = user_agent("me@example.org")
    assert ua.startswith("doppel-data/") and "(me@example.org) requests/" in ua


def test_contact_is_required_on_wikimedia_hosts_only() -> None:
    assert is_wikimedia("https://commons.wikimedia.org/w/api.php")
    assert not is_wikimedia("http://127.0.0.1:8080/api.php")
    with pytest.raises(UsageError):
        require_contact("https://commons.wikimedia.org/w/api.php", None)
    require_contact("http://127.0.0.1:8080/api.php", None)


UNREACHABLE = {
    "refused": ("http://127.0.0.1:9", ["nothing answers at http://127.0.0.1:9/"]),
    "unresolved": ("http://doppel-data-test.invalid", ["doppel-data-test.invalid", "resolve"]),
}
REACHING = {  # every command that asks a host: its arguments, the host's address last
    "crawl": lambda url: ["crawl", "X", "--api-url", f"{url}/w/api.php"],
    "megascenes": lambda url: ["megascenes", "1", "--root", f"{url}/"],
    "discover": lambda url: ["discover", "--api-url", f"{url}/w/api.php"],
    "discover --megascenes": lambda url: ["discover", "--megascenes", "--root", f"{url}/"],
    "megadepth --megascenes": lambda url: ["megadepth", "--megascenes", "1", "--root", f"{url}/"],
    "build": lambda url: ["build", "LIST", "--api-url", f"{url}/w/api.php"],
}
REAL_WAITS = {"DOPPEL_DATA_SLEEP_SCALE": "1"}  # the backoff a user waits, not the tests' 1%


def _offline(tmp_path: Path, command: str, url: str) -> tuple[list, Path]:
    """The command's arguments against ``url`` with the default retries, and its output."""
    out = tmp_path / ("o.csv" if command.startswith("discover") else "out")
    args = [*REACHING[command](url), "--out", out]
    if command == "build":
        rows = [(f"s{i}", f"Category:Place {i}", "train") for i in range(4)]
        args[1] = landmarks(tmp_path / "lm.csv", [*rows, ("fake", "synth:1", "train")])
        args += ["--contact", "tests@example.org"]
    elif command != "crawl" and command != "discover":
        args += ["--cache", tmp_path / "cache"]
    return args, out


@pytest.mark.parametrize("how", list(UNREACHABLE))
@pytest.mark.parametrize("command", list(REACHING))
def test_an_unreachable_host_ends_the_run_in_one_line_before_any_work(
    tmp_path: Path, command: str, how: str
) -> None:
    """A machine without network, or a wrong address: one line naming the host, exit 3 (the
    network's failure: retry later), within seconds at the waits a user gets (no backoff for a
    host that never answered), and nothing written: no output folder, no scene folder."""
    url, words = UNREACHABLE[how]
    args, out = _offline(tmp_path, command, url)
    t = time.monotonic()
    proc = cli(*args, env=REAL_WAITS, timeout=120)
    seconds = time.monotonic() - t
    refused(proc, 3, *words)
    assert len([ln for ln in proc.stderr.splitlines() if ln.strip()]) == 1, proc.stderr
    assert seconds < 10, seconds
    assert not out.exists()


def test_a_build_checks_every_host_its_list_needs(tmp_path: Path) -> None:
    """Commons answers (a real HTTP server here), the MegaScenes bucket does not: the build
    names the bucket, before any scene folder."""
    lm = tmp_path / "lm.csv"
    lm.write_text(
        "scene,category,split,source,megascenes_id\n"
        "a,Category:A,train,,\n"
        "b,Category:B,train,megascenes,7\n"
    )
    (tmp_path / "b.toml").write_text('[megascenes]\nroot = "http://127.0.0.1:9/"\n')
    with answering(404) as wiki:
        proc = cli(
            "build", lm, "--api-url", f"{wiki}/w/api.php", "--config", tmp_path / "b.toml",
            "--out", tmp_path / "out", env=REAL_WAITS, timeout=120,
        )  # fmt: skip
    refused(proc, 3, "nothing answers at http://127.0.0.1:9/")
    assert not (tmp_path / "out" / "scenes").exists()


def test_a_host_that_answered_once_is_retried() -> None:
    """Retries are for a host that answered and then failed: the old case, unchanged."""
    from doppel_data.web import reach

    reach.mark_answered("http://127.0.0.1:9/w/api.php")
    assert reach.answered("http://127.0.0.1:9/other") and not reach.answered("http://127.0.0.1:8/")
    assert reach.remote("/data/mirror") is None and reach.remote("s3://megascenes/") is None
    from doppel_data.bucket.options import BucketConfig

    assert BucketConfig(root="s3://megascenes/").hosts()[0].startswith("https://megascenes.s3.")
    assert reach.remote(BucketConfig(root="/data/mirror").hosts()[0]) is None
