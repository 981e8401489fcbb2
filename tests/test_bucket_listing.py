"""Models over HTTP(S): listed by S3's ListObjectsV2, page after page, where the server
answers it (MegaScenes' bucket does, anonymously), probed where it refuses (403)."""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import escape

import pytest
from hypothesis import given
from hypothesis import strategies as st

from doppel_data.bucket.models import fetch_models, model_key
from doppel_data.bucket.roots import HttpRoot, parse_listing
from doppel_data.colmap.models import MODEL_FILES
from doppel_data.web.http import Politeness
from tests.bucket import BucketServer

SCENE = 7


def _bucket(root: Path, numbers: list[int]) -> Path:
    """A bucket holding the scene's models ``numbers`` (their three files each)."""
    for n in numbers:
        for file in MODEL_FILES:
            path = root / model_key(SCENE, "colmap", n, file)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(f"{n}/{file}".encode())
    return root


def _fetch(tmp_path: Path, server: BucketServer) -> list[str]:
    root = HttpRoot(server.url, Politeness(), tmp_path / "cache")
    return [p.name for p in fetch_models(root, SCENE, tmp_path / "models")]


@pytest.mark.parametrize("page", [1, 2, 1000])
def test_models_are_listed_page_after_page_and_a_gap_keeps_the_later_ones(
    tmp_path: Path, page: int
) -> None:
    """Models 0, 1 and 3 (no 2): all three, however few keys a page holds (the token
    followed), with one listing request a page and no probe."""
    server = BucketServer(_bucket(tmp_path / "bucket", [0, 1, 3]), page=page)
    server.start()
    try:
        assert _fetch(tmp_path, server) == ["0", "1", "3"]
    finally:
        server.stop()
    lists = [status for path, status, _ in server.log if path == "?list-type=2"]
    assert lists == [200] * -(-3 // page)
    got = {p for p, status, _ in server.log if status == 200 and p != "?list-type=2"}
    assert got == {model_key(SCENE, "colmap", n, f) for n in (0, 1, 3) for f in MODEL_FILES}


def test_a_server_that_refuses_to_list_is_probed(tmp_path: Path) -> None:
    """403 to ListObjectsV2: the numbers are probed until one is missing, as before (so a
    gap ends them there: what listing fixes)."""
    server = BucketServer(_bucket(tmp_path / "bucket", [0, 1, 3]), listing=False)
    server.start()
    try:
        assert _fetch(tmp_path, server) == ["0", "1"]
    finally:
        server.stop()
    assert ("?list-type=2", 403) in [(p, s) for p, s, _ in server.log]


NAMES = st.text(
    alphabet=st.characters(blacklist_categories=("Cs", "Cc", "Cn")), min_size=1, max_size=20
)


@given(
    folders=st.lists(NAMES, max_size=8),
    token=st.one_of(st.none(), st.text(alphabet="abcXYZ019+/=_-", min_size=1, max_size=40)),
    ns=st.booleans(),
)
def test_a_listing_page_parses_back_to_its_folders_and_token(
    folders: list[str], token: str | None, ns: bool
) -> None:
    attr = ' xmlns="http://s3.amazonaws.com/doc/2006-03-01/"' if ns else ""
    body = f'<?xml version="1.0" encoding="UTF-8"?><ListBucketResult{attr}>'
    body += f"<IsTruncated>{'true' if token else 'false'}</IsTruncated>"
    if token:
        body += f"<NextContinuationToken>{escape(token)}</NextContinuationToken>"
    body += "".join(
        f"<CommonPrefixes><Prefix>{escape(f)}</Prefix></CommonPrefixes>" for f in folders
    )
    body += "<Contents><Key>a/b.bin</Key></Contents></ListBucketResult>"
    assert parse_listing(body.encode()) == (folders, token)


@pytest.mark.parametrize(
    "body",
    [
        b"<Error><Code>AccessDenied</Code></Error>",
        b"not xml at all",
        b'<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "aaaa">]><ListBucketResult/>',
        b"",
    ],
)
def test_what_is_not_a_listing_is_none(body: bytes) -> None:
    assert parse_listing(body) is None
