"""discover and check-landmarks against the test wiki."""

from __future__ import annotations

import csv
from pathlib import Path

from doppel_data.stages.discover import runner as discover
from tests.helpers import cli
from tests.mediawiki import fixture
from tests.mediawiki.wiki import LocalWiki


def test_discover_by_search_and_by_seed(wiki: LocalWiki, tmp_path: Path) -> None:
    found = {
        "search.csv": [fixture.GEO_ROOT, fixture.LIC_ROOT, fixture.ROOT],
        "seed.csv": [fixture.ROOT],
    }
    for kw, name in (({}, "search.csv"), ({"seed": [f"{fixture.ROOT} (old name)"]}, "seed.csv")):
        out = discover.run(discover.DiscoverConfig(api_url=wiki.api_url, **kw), tmp_path / name)
        rows = {r["category"]: r for r in csv.DictReader(out.open())}
        assert list(rows) == [f"Category:{c}" for c in found[name]]
        if name == "search.csv":  # the second landmark of the test wiki: two sides
            geo = rows[f"Category:{fixture.GEO_ROOT}"]
            assert geo["directions"] == "north;south" and geo["has_opposite"] == "True"
            one_side = rows[f"Category:{fixture.LIC_ROOT}"]  # the licenses' landmark: north only
            assert one_side["directions"] == "north" and one_side["has_opposite"] == "False"
        row = rows[f"Category:{fixture.ROOT}"]
        assert row["directions"] == "east;north;south;west" and row["has_opposite"] == "True"
        assert row["labelled_subcategories"] == "4"
        assert "north:10" in row["files_per_direction"]  # from the wiki's own counts


def test_check_landmarks_says_what_exists(wiki: LocalWiki, tmp_path: Path) -> None:
    lm = tmp_path / "lm.csv"
    lm.write_text(
        "scene,category,split\n"
        f"arch,{fixture.ROOT} (old name),train\n"
        f"carolina,{fixture.CAROLINA},train\n"
        "ghost,No such landmark,test\n"
        "made,synth:1,train\n"
    )
    cmd = ["check-landmarks", str(lm), "--api-url", wiki.api_url, "--out", str(tmp_path / "c.csv")]
    proc = cli(*cmd)
    assert proc.returncode == 1
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("arch: ") and f"redirects to Category:{fixture.ROOT}" in lines[0]
    assert "4 direction subcategories" in lines[0] and "opposite: True" in lines[0]
    assert "0 direction subcategories" in lines[1]
    assert lines[2] == "ghost: No such landmark: MISSING"
    assert lines[3] == "made: synth:1: ok"
    assert "1/4 landmarks missing: ghost" in proc.stderr
    with open(tmp_path / "c.csv", encoding="utf-8") as f:
        checked = list(csv.DictReader(f))
    assert [r["scene"] for r in checked] == ["arch", "carolina", "ghost", "made"]
    arch = checked[0]
    assert arch["exists"] == "True" and arch["redirected"] == "True"
    assert arch["resolved_title"] == fixture.ROOT and arch["direction_subcategories"] == "4"
    counts = dict(kv.split(":") for kv in arch["files_per_direction"].split(";"))
    assert set(counts) == {"north", "south", "east", "west"} and int(counts["north"]) > 0
    assert checked[2]["exists"] == "False" and checked[3]["exists"] == "True"
