"""Politeness pieces that need no server."""

from __future__ import annotations

import email.utils
import time
from pathlib import Path

import pytest

from doppel_data.errors import UsageError
from doppel_data.web.http import is_wikimedia, parse_retry_after, require_contact, user_agent
from tests.helpers import cli, refused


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
    "crawl": lambda url: ["crawl", "X", "--retries", "1", "--api-url", f"{url}/w/api.php"],
    "megascenes": lambda url: ["megascenes", "1", "--retries", "1", "--root", f"{url}/"],
    "discover --megascenes": lambda url: [
        "discover",
        "--megascenes",
        "--retries",
        "1",
        "--root",
        f"{url}/",
    ],
}


@pytest.mark.parametrize("how", list(UNREACHABLE))
@pytest.mark.parametrize("command", list(REACHING))
def test_an_unreachable_host_is_exit_3_with_the_host_named(
    tmp_path: Path, command: str, how: str
) -> None:
    """A refused connection or a name that does not resolve is the network's failure (exit
    3: retry later), the same for every command, and names the host."""
    url, words = UNREACHABLE[how]
    out = tmp_path / ("o.csv" if command.startswith("discover") else "o")
    args = [*REACHING[command](url), "--out", out, "--cache", tmp_path / "cache"]
    if command == "crawl":
        args = args[:-2]  # the crawl keeps no bucket cache
    refused(cli(*args), 3, *words)
