"""The crawler against a real MediaWiki on 127.0.0.1 (tests/mediawiki)."""

from __future__ import annotations

import hashlib
import itertools
import os
import re
import signal
import subprocess
import time
from collections import Counter
from pathlib import Path

import pandas as pd
import pytest
from PIL import Image

from doppel_data.errors import UsageError
from doppel_data.stages.crawl import runner as crawl
from tests.helpers import (
    cli,
    describe_their_files,
    refused,
    run_stage,
    start,
)
from tests.mediawiki import fixture
from tests.mediawiki.wiki import LocalWiki

CONTACT = "tests@example.org"


def config(wiki: LocalWiki, **kw) -> crawl.CrawlConfig:
    kw.setdefault("category", fixture.ROOT)
    kw.setdefault("width", 250)
    return crawl.CrawlConfig(api_url=wiki.api_url, contact=CONTACT, **kw)


def images(scene_dir: Path) -> pd.DataFrame:
    df = pd.read_parquet(scene_dir / "images.parquet")
    return df.set_index(df["title"].str.removeprefix("File:"))


def none_if_na(value: object) -> object:
    return None if pd.isna(value) else value


def image_gets(wiki: LocalWiki) -> Counter:
    return Counter(r["uri"] for r in wiki.requests_seen() if r["uri"].startswith("/images/"))


def test_every_image_gets_its_label_and_status(wiki: LocalWiki, tmp_path: Path) -> None:
    scene_dir = run_stage("crawl", config(wiki), tmp_path)
    df = images(scene_dir)
    for title, (_, direction, status) in fixture.FILES.items():
        if status == "absent":
            assert title not in df.index, f"{title} is below --max-depth"
            continue
        row = df.loc[title]
        assert none_if_na(row["direction"]) == direction, title
        if title not in fixture.SAME_BYTES and title not in fixture.SAME_BYTES.values():
            assert row["status"] == status, (title, row["reason"])
    # same bytes under two titles: downloaded once, both rows point at the one file
    a, b = df.loc["North 1.jpg"], df.loc["North 1 copy.jpg"]
    assert sorted([a["status"], b["status"]]) == ["ok", "skipped"]
    assert a["local_path"] == b["local_path"]
    assert df.loc["Twin a.jpg", "reason"].startswith("conflicting labels")
    assert df.index.is_unique and df["image_id"].is_unique
    assert df.loc["Gone 1.jpg", "reason"].startswith("HTTP 404")


def test_files_on_disk_match_the_manifest(wiki: LocalWiki, tmp_path: Path) -> None:
    scene_dir = run_stage("crawl", config(wiki), tmp_path)
    df = images(scene_dir)
    ok = df[df["status"] == "ok"]
    assert len(ok) == sum(1 for *_, s in fixture.FILES.values() if s == "ok")
    for _, row in ok.iterrows():
        with Image.open(scene_dir / row["local_path"]) as im:
            assert im.size == (row["local_width"], row["local_height"])
        assert row["local_width"] <= 250
        assert row["license"] == "CC BY-SA 4.0"
        assert row["license_url"] == "https://creativecommons.org/licenses/by-sa/4.0"
        assert re.fullmatch(r"Photographer \d+ & friends", row["artist"])
        assert row["url"].startswith(wiki.server) and row["sha1"] in row["local_path"]
    assert describe_their_files(scene_dir / "images.parquet") == len(ok)
    # each file fetched once, although Relief 1 is in two categories and North 1 has a twin
    gets = image_gets(wiki)
    assert max(gets.values()) == 1 and sum(gets.values()) == len(ok) + 1  # + Gone 1 (404)
    assert not list((scene_dir / "images").glob(".tmp-*"))


def test_walk_follows_redirects_ends_on_cycles_and_stops_at_depth(
    wiki: LocalWiki, tmp_path: Path
) -> None:
    scene_dir = run_stage("crawl", config(wiki, category=f"{fixture.ROOT} (old name)"), tmp_path)
    cats = pd.read_parquet(scene_dir / "categories.parquet").set_index("title")
    titles = {t.removeprefix("Category:") for t in cats.index}
    assert fixture.WEST in titles  # only reachable through the soft redirect
    assert fixture.TOO_DEEP not in titles and fixture.DEEPER in titles
    assert "Old south category" not in titles  # the hard redirect resolves to its target
    root = cats.loc[f"Category:{fixture.ROOT}"]
    assert root["redirect_from"] == f"Category:{fixture.ROOT} (old name)"
    assert cats.loc[f"Category:{fixture.DEEPER}", "depth"] == 4
    assert cats.loc[f"Category:{fixture.DETAILS}", "rule"].startswith("inherited from")
    assert cats.index.is_unique
    df = images(scene_dir)
    assert (df["title"].str.startswith("File:Large")).sum() == fixture.N_LARGE


def test_user_agent_and_maxlag_on_every_request(wiki: LocalWiki, tmp_path: Path) -> None:
    run_stage("crawl", config(wiki), tmp_path)
    seen = wiki.requests_seen()
    assert seen
    ua = re.compile(r"doppel-data/\S+ \(tests@example\.org\) requests/\S+")
    assert all(ua.fullmatch(r["ua"]) for r in seen), {r["ua"] for r in seen}
    api = [r["uri"] for r in seen if r["uri"].startswith("/api.php")]
    assert api and all("maxlag=5" in uri for uri in api)


def test_retry_after_is_honoured_for_429_503_and_maxlag(wiki: LocalWiki, tmp_path: Path) -> None:
    wiki.set_rules(
        [
            {
                "match": "#^/api\\.php#",
                "do": "status",
                "status": 429,
                "retry_after": "10",
                "times": 1,
            },
            {"match": "#^/images/#", "do": "status", "status": 503, "retry_after": "5", "times": 1},
        ]
    )
    wiki.set_lag(30, 1)
    env = {"DOPPEL_DATA_SLEEP_SCALE": "0.1"}
    proc = start(
        "crawl",
        fixture.ROOT,
        "--out",
        str(tmp_path),
        "--api-url",
        wiki.api_url,
        "--contact",
        CONTACT,
        "--width",
        "250",
        env=env,
    )
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    seen = wiki.requests_seen()
    waits = {}
    for before, after in itertools.pairwise(seen):
        if before["rule"] == "status" and before["uri"].startswith("/api.php"):
            waits["429"] = after["t"] - before["t"]
    assert waits["429"] >= 10 * 0.1 * 0.95
    i503 = next(i for i, r in enumerate(seen) if r["rule"] == "status" and "/images/" in r["uri"])
    retry = next(r for r in seen[i503 + 1 :] if r["uri"] == seen[i503]["uri"])
    assert retry["t"] - seen[i503]["t"] >= 5 * 0.1 * 0.95
    # maxlag: MediaWiki asks for Retry-After 5 s; the same query comes again after it
    assert len([r for r in seen if r["uri"].startswith("/api.php")]) >= 3
    assert (tmp_path / "test_arch" / "images.parquet").exists()


def test_lagged_server_after_all_retries_is_a_clear_error(wiki: LocalWiki, tmp_path: Path) -> None:
    wiki.set_lag(30, 100)
    proc = start(
        "crawl",
        fixture.ROOT,
        "--out",
        str(tmp_path),
        "--api-url",
        wiki.api_url,
        "--contact",
        CONTACT,
        "--width",
        "250",
        "--retries",
        "2",
        env={"DOPPEL_DATA_SLEEP_SCALE": "0.01"},
    )
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 3
    assert "maxlag" in err and "Traceback" not in err


def test_corrupt_and_truncated_downloads(wiki: LocalWiki, tmp_path: Path) -> None:
    wiki.set_rules(
        [
            {"match": "#/East_1\\.jpg#", "do": "corrupt", "times": 1},  # retried once: ok
            {"match": "#/West_1\\.jpg#", "do": "corrupt", "times": 5},  # stays corrupt: failed
            {"match": "#/Detail_1\\.jpg#", "do": "truncate", "times": 1},  # dropped: retried
            {"match": "#/Deeper_1\\.jpg#", "do": "status", "status": 500, "times": 2},
        ]
    )
    os.environ["DOPPEL_DATA_SLEEP_SCALE"] = "0.01"
    try:
        df = images(run_stage("crawl", config(wiki), tmp_path))
    finally:
        del os.environ["DOPPEL_DATA_SLEEP_SCALE"]
    assert df.loc["East 1.jpg", "status"] == "ok"
    assert df.loc["Detail 1.jpg", "status"] == "ok"
    assert df.loc["Deeper 1.jpg", "status"] == "ok"  # 5xx: backed off and retried
    assert df.loc["West 1.jpg", "status"] == "failed"
    assert "does not decode" in df.loc["West 1.jpg", "reason"]
    gets = image_gets(wiki)
    assert next(v for k, v in gets.items() if "West_1" in k) == 2  # one retry, then recorded


def test_redirects_only_to_hosts_the_api_named(wiki: LocalWiki, tmp_path: Path) -> None:
    other = wiki.server.replace("127.0.0.1", "127.0.0.2")
    md5 = hashlib.md5(b"South_2.png").hexdigest()
    south = f"/images/{md5[0]}/{md5[:2]}/South_2.png"  # MediaWiki's hashed upload path
    wiki.set_rules(
        [
            {"match": "#/East_1\\.jpg#", "do": "redirect", "location": f"{other}/images/x.jpg"},
            {"match": "#/South_2\\.png#", "do": "redirect", "location": south},
            {
                "match": "#/West_1\\.jpg#",
                "do": "redirect",
                "location": wiki.server.replace("http:", "https:") + "/images/x.jpg",
            },
        ]
    )
    df = images(run_stage("crawl", config(wiki, original=True), tmp_path))
    assert df.loc["East 1.jpg", "status"] == "failed"
    assert "unknown host" in df.loc["East 1.jpg", "reason"]
    assert df.loc["South 2.png", "status"] == "ok"  # same host: followed
    assert "another scheme" in df.loc["West 1.jpg", "reason"]


def test_originals_match_their_sha1(wiki: LocalWiki, tmp_path: Path) -> None:
    scene_dir = run_stage("crawl", config(wiki, original=True, max_images=5), tmp_path)
    df = images(scene_dir)
    ok = df[df["status"] == "ok"]
    assert len(ok) == 5
    assert (df["reason"] == "over --max-images 5").any()
    for _, row in ok.iterrows():
        data = (scene_dir / row["local_path"]).read_bytes()
        assert hashlib.sha1(data).hexdigest() == row["sha1"]
        assert (row["local_width"], row["local_height"]) == (row["width"], row["height"])


def test_all_images_and_direction_overrides(wiki: LocalWiki, tmp_path: Path) -> None:
    csv = tmp_path / "directions.csv"
    csv.write_text(f"category,direction\n{fixture.NIGHT},back\n{fixture.EAST},\n")
    df = images(run_stage("crawl", config(wiki, directions=csv), tmp_path / "a"))
    assert df.loc["Night 1.jpg", "direction"] == "back"
    assert none_if_na(df.loc["East 1.jpg", "direction"]) is None
    df = images(run_stage("crawl", config(wiki, all_images=True), tmp_path / "b"))
    assert df.loc["Carolina 1.jpg", "status"] == "ok"
    assert pd.isna(df.loc["Carolina 1.jpg", "direction"])


def test_dry_run_prints_the_tree_and_downloads_nothing(wiki: LocalWiki, tmp_path: Path) -> None:
    proc = start(
        "crawl",
        fixture.ROOT,
        "--out",
        str(tmp_path),
        "--api-url",
        wiki.api_url,
        "--dry-run",
        "--width",
        "250",
        env={"COLUMNS": "200"},
    )
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "North facade of Test Arch: 10 files, north (en: direction+noun 'north facade')" in out
    assert "inherited from Category:Reliefs of Test Arch" in out
    assert "Test Arch replica in North Carolina: 1 files, no label" in out
    assert not image_gets(wiki) and not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["No such landmark"], "does not exist"),
        ([fixture.ROOT, "--width", "1000"], "not a Wikimedia standard thumbnail width"),
    ],
)
def test_expected_failures_exit_2_with_one_line(
    wiki: LocalWiki, tmp_path: Path, args: list[str], needle: str
) -> None:
    proc = start("crawl", *args, "--out", str(tmp_path), "--api-url", wiki.api_url)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert needle in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_wikimedia_host_needs_a_contact(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DOPPEL_DATA_CONTACT", raising=False)
    with pytest.raises(UsageError, match="contact"):
        run_stage("crawl", crawl.CrawlConfig(category="Arc de Triomphe"), tmp_path)


@pytest.mark.slow
def test_sigkill_at_any_moment_then_resume_gives_the_same_manifest(
    wiki: LocalWiki, tmp_path: Path
) -> None:
    args = ["--api-url", wiki.api_url, "--contact", CONTACT, "--width", "250", "--downloads", "2"]
    ref = start("crawl", fixture.ROOT, "--out", str(tmp_path / "ref"), *args)
    assert ref.wait(120) == 0
    wiki.clear_log()
    # slow the server a little so that kills land in the walk, the listing and the downloads
    wiki.set_rules(
        [
            {"match": "#^/api#", "do": "delay", "ms": 30, "times": 10**6},
            {"match": "#^/images/#", "do": "delay", "ms": 15, "times": 10**6},
        ]
    )
    out = tmp_path / "killed"
    kills, finished = 0, False
    for delay in [0.7 + 0.2 * k for k in range(40)]:
        proc = start("crawl", fixture.ROOT, "--out", str(out), *args)
        try:
            finished = proc.wait(delay) == 0
            if finished:
                break
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
    assert finished and kills >= 2
    ref_df = pd.read_parquet(tmp_path / "ref" / "test_arch" / "images.parquet")
    got = pd.read_parquet(out / "test_arch" / "images.parquet")
    pd.testing.assert_frame_equal(ref_df, got)
    assert not list((out / "test_arch" / "images").glob(".tmp-*"))
    # a file already in place is never fetched again: only the (at most 2) in flight at a kill
    gets = image_gets(wiki)
    refetched = sum(n - 1 for n in gets.values() if n > 1)
    assert refetched <= 2 * kills
    # and a finished crawl is not redone
    again = start("crawl", fixture.ROOT, "--out", str(out), *args)
    wiki.clear_log()
    assert again.wait(60) == 0
    assert not wiki.requests_seen()


def test_bot_password_login_through_mwclient(wiki: LocalWiki, tmp_path: Path) -> None:
    from doppel_data.web.api import connect
    from doppel_data.web.http import Politeness

    password = "doppeltestbotpassword0123456789a"
    try:
        wiki.php(
            "createBotPassword.php", "--appid", "crawler", "--grants", "basic", "Admin", password
        )
    except RuntimeError as e:  # the session's wiki already has it (a rerun)
        assert "exists" in str(e)
    api = connect(
        wiki.api_url, Politeness(contact=CONTACT), user="Admin@crawler", password=password
    )
    who = api.call({"action": "query", "meta": "userinfo"})["query"]["userinfo"]
    assert who["name"] == "Admin" and not who.get("anon")
    assert all(CONTACT in r["ua"] for r in wiki.requests_seen())
    with pytest.raises(UsageError, match="login as Admin@crawler refused"):
        connect(
            wiki.api_url, Politeness(contact=CONTACT), user="Admin@crawler", password="wrong" * 7
        )
    # a crawl logged in gets the same files
    df = images(
        run_stage("crawl", config(wiki, bot_user="Admin@crawler", bot_password=password), tmp_path)
    )
    assert (df["status"] == "ok").sum() > 0


def test_geometry_labels_photos_outside_direction_categories(
    wiki: LocalWiki, tmp_path: Path
) -> None:
    """The root's {{Object location}} places the landmark; EXIF (read by the wiki) and
    {{Location}} templates place the cameras; conflicts are caught, unlabelled, and downloaded
    for the review page."""
    df = images(run_stage("crawl", config(wiki, category=fixture.GEO_ROOT), tmp_path))
    for title, (_, camera, how, direction, source, reason) in fixture.GEO_FILES.items():
        row = df.loc[title]
        assert none_if_na(row["direction"]) == direction, title
        assert none_if_na(row["label_source"]) == source, title
        assert none_if_na(row["geo_reason"]) == reason, (title, row["geo_reason"])
        if camera is not None:
            assert row["geo_source"] == ("exif" if how == "exif" else "location-template")
        # every labelled photo, geometry's alone too, is downloaded, and so is a conflict
        want = "ok" if direction or source == "conflict" else "skipped"
        assert row["status"] == want, (title, row["reason"])
    conflict = df.loc["Geo conflict.jpg"]
    assert conflict["geo_direction"] == "south"
    assert "category north" in conflict["direction_rule"]


def test_geometry_costs_no_extra_request(wiki: LocalWiki, tmp_path: Path) -> None:
    """EXIF and wikitext come in the listing requests the crawl makes anyway."""
    counts = []
    for k, extra in enumerate(({}, {"lat": 48.0, "lon": 2.0})):
        wiki.clear_log()
        run_stage("crawl", config(wiki, **extra), tmp_path / str(k))
        counts.append(sum(r["uri"].startswith("/api.php") for r in wiki.requests_seen()))
    assert counts[0] == counts[1] > 0


def test_license_rule_judges_the_license_records_commons_gives(
    wiki: LocalWiki, tmp_path: Path
) -> None:
    """Photos planted with every kind of license record: the split's default rule keeps the
    free ones (an anonymous one only under CC0 or public domain) and names why it refuses
    the others; the credits read author and link from what the crawl stored."""
    from doppel_data.publish.licenses import DEFAULT_LICENSES, allowed_families, refusals
    from doppel_data.stages.export.credits import Catalog

    scene_dir = run_stage("crawl", config(wiki, category=fixture.LIC_ROOT), tmp_path / "scenes")
    df = images(scene_dir)
    assert set(fixture.LICENSE_FILES) <= set(df.index)
    refused = refusals(df.itertuples(index=False), allowed_families(DEFAULT_LICENSES))
    for title, (artist, lic, why) in fixture.LICENSE_FILES.items():
        row = df.loc[title]
        assert row["status"] == "ok", (title, row["reason"])
        assert none_if_na(row["license"]) == lic, title
        plain = artist and artist.replace("<b>", "").replace("</b>", "")
        assert none_if_na(row["artist"]) == plain, title  # markup removed
        assert refused.get(row["image_id"]) == why, title
    row = df.loc["Lic by-sa.jpg"]
    credit = Catalog(tmp_path).row(
        "x.jpg", f"scenes/{scene_dir.name}/{row['local_path']}", row["image_id"]
    )
    assert credit["author"] == "Ann Author" and credit["license"] == "CC BY-SA 4.0"
    assert credit["source_url"] == row["description_url"] and "File:Lic" in credit["source_url"]


def test_unresolvable_host_fails_fast(tmp_path: Path) -> None:
    t = time.monotonic()
    proc = cli(
        "crawl",
        "X",
        "--api-url",
        "http://doppel-data-test.invalid/w/api.php",
        "--out",
        "o",
        cwd=tmp_path,
    )
    refused(proc, 3, "doppel-data-test.invalid", "does not resolve")
    assert time.monotonic() - t < 5


def test_a_state_from_before_files_were_described_resumes(tmp_path: Path) -> None:
    """A crawl state written before downloads kept their file's size and dHash opens, keeps
    what it downloaded (without them: split hashes those photos) and records both from then
    on."""
    import sqlite3

    from doppel_data.stages.crawl.state import CrawlState

    path = tmp_path / "state.sqlite"
    old = sqlite3.connect(path)
    old.execute(
        "CREATE TABLE downloads (sha1 TEXT PRIMARY KEY, variant TEXT NOT NULL, "
        "status TEXT NOT NULL, reason TEXT, local_path TEXT, local_width INTEGER, "
        "local_height INTEGER)"
    )
    old.execute("INSERT INTO downloads VALUES ('a', 'w250', 'ok', NULL, 'images/a.jpg', 4, 3)")
    old.commit()
    old.close()
    state = CrawlState(path)
    new = {"status": "ok", "local_path": "images/b.jpg", "local_width": 4, "local_height": 3}
    state.save_download("b", "w250", new | {"local_bytes": 900, "dhash": "00ff00ff00ff00ff"})
    got = state.downloads()
    state.close()
    assert got["a"]["local_path"] == "images/a.jpg" and got["a"]["dhash"] is None
    assert (got["b"]["local_bytes"], got["b"]["dhash"]) == (900, "00ff00ff00ff00ff")
