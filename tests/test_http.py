"""Politeness pieces that need no server."""

from __future__ import annotations

import email.utils
import time

import pytest

from doppel_data.errors import UsageError
from doppel_data.web.http import is_wikimedia, parse_retry_after, require_contact, user_agent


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
