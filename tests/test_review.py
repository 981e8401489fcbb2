"""review: decisions by keyboard in headless Chromium, kept across a killed server, honoured
by mine-pairs, the filter, split and validate; CSV export and import; bad input."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
from pathlib import Path

import pandas as pd
import pytest
import requests
from PIL import Image

from tests.browser import chromium
from tests.helpers import command

CLI = command()
IMAGE_BUTTONS = ["btn-keep", "btn-opposite", "btn-move-north", "btn-move-south", "btn-drop"]
PAIR_BUTTONS = ["btn-correct", "btn-wrong", "btn-drop"]
NAV_BUTTONS = ["btn-prev", "btn-next", "btn-undo"]


@pytest.fixture
def scenes(mined_scene: Path, tmp_path: Path) -> Path:
    """A copy of the session's mined scene, free to change: ``<tmp>/scenes/arch``."""
    out = tmp_path / "scenes"
    shutil.copytree(mined_scene.parent, out)
    return out


def planted(scene: Path) -> set[str]:
    images = pd.read_parquet(scene / "images.parquet")
    return set(images.loc[images["direction"] != images["true_direction"], "image_id"])


def serve(scenes: Path) -> tuple[subprocess.Popen, str]:
    """The server and the URL it printed (with its token)."""
    server = subprocess.Popen(
        [*CLI, "review", str(scenes)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    address = server.stdout.readline().strip()
    assert address.startswith("http://127.0.0.1:") and "?token=" in address, server.stderr.read()
    return server, address


def client(address: str) -> tuple[requests.Session, str]:
    """A session holding the cookie the token URL gives, and the server's base URL."""
    session = requests.Session()
    assert session.get(address, timeout=10).status_code == 200
    return session, address.split("?")[0]


def strict_json(text: str) -> object:
    """JSON as a browser parses it: NaN and Infinity are errors."""

    def refuse(name: str) -> object:
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def decisions(scene: Path) -> pd.DataFrame:
    path = scene / "review.parquet"
    return pd.read_parquet(path) if path.is_file() else pd.DataFrame(columns=["kind"])


def layout(browser, buttons: list[str]) -> dict:
    """The page once it shows ``buttons`` (the next item drawn) and every image loaded."""
    script = (
        "return {images: Array.from(document.images).map(i => "
        "[i.getAttribute('src'), i.complete && i.naturalWidth > 0]), "
        "buttons: Array.from(document.querySelectorAll('button')).map(b => b.id), "
        "counter: document.getElementById('counter').textContent};"
    )

    def ready(v: dict) -> dict | None:
        drawn = set(buttons) <= set(v["buttons"])
        return v if drawn and v["images"] and all(ok for _, ok in v["images"]) else None

    return browser.wait(lambda: ready(browser.run(script)))


@pytest.mark.browser
def test_keyboard_review_fixes_the_planted_images_and_survives_a_kill(
    scenes: Path, tmp_path: Path
) -> None:
    scene = scenes / "arch"
    wrong = planted(scene)
    assert len(wrong) == 2
    server, address = serve(scenes)
    try:
        with chromium(tmp_path / "profile") as browser:
            browser.get(address)
            page = layout(browser, IMAGE_BUTTONS)
            assert set(IMAGE_BUTTONS + NAV_BUTTONS) <= set(page["buttons"])
            assert page["counter"].startswith("0 decided / ")
            shot = browser.screenshot(tmp_path / "image.png")
            with Image.open(shot) as im:
                assert im.size[0] >= 800 and im.size[1] >= 500
            # one key press an image: "o" moves it to the opposite side
            for n in range(1, len(wrong) + 1):
                browser.press("o")
                browser.wait(lambda n=n: len(decisions(scene)) == n)
            page = layout(browser, PAIR_BUTTONS)  # the queue moved on to the pairs
            assert set(PAIR_BUTTONS + NAV_BUTTONS) <= set(page["buttons"])
            assert any("/pair?" in src for src, _ in page["images"])
            # beside the counts, where the inliers fall (drawn on both photos)
            caption = browser.run("return document.querySelector('.tile div').textContent;")
            assert "verified matches; inliers in " in caption, caption
            assert "% of the shared view; " in caption and "% of what both see unmatched" in caption
            browser.get(address)  # reloaded after image decisions: the pairs come next
            page = layout(browser, PAIR_BUTTONS)
            assert page["counter"].startswith("2 decided / ")
            browser.press("x")  # drop the hardest negative (a decision with no direction)
            browser.wait(lambda: len(decisions(scene)) == 3)
            browser.get(address.split("?")[0])  # reloaded: the cookie lets it in, strict JSON
            page = layout(browser, PAIR_BUTTONS)
            assert page["counter"].startswith("3 decided / ")
    finally:
        server.send_signal(signal.SIGKILL)  # mid-queue, no chance to clean up
        server.wait(10)
    got = decisions(scene)
    moved = got[got["kind"] == "image"]
    assert set(moved["image_id"]) == wrong and set(moved["decision"]) == {"move"}
    truth = pd.read_parquet(scene / "images.parquet").set_index("image_id")["true_direction"]
    assert all(moved["direction"].to_numpy() == truth[moved["image_id"]].to_numpy())
    dropped = got[got["kind"] == "pair"].iloc[0]
    assert dropped["decision"] == "drop"

    # a new server resumes: the three decisions are there
    server, address = serve(scenes)
    try:
        session, base = client(address)
        listing = strict_json(session.get(base + "api/items", timeout=10).text)
        assert len(listing["decisions"]) == 3
    finally:
        server.terminate()
        server.wait(10)

    # later stages honour the decisions
    out = subprocess.run(
        [
            *CLI,
            "split",
            "--scenes",
            str(scenes),
            "--landmarks",
            str(landmarks(tmp_path)),
            "--out",
            str(tmp_path / "m"),
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "run doppel-data mine-pairs" in out.stderr  # reviews changed
    subprocess.run([*CLI, "mine-pairs", str(scene)], check=True, capture_output=True)
    pairs = pd.read_parquet(scene / "pairs.parquet")
    for side in ("a", "b"):
        rows = pairs[pairs[f"image_{side}"].isin(wrong)]
        assert (rows[f"direction_{side}"] == rows[f"image_{side}"].map(truth)).all()
    same = pairs["image_a"].map(truth) == pairs["image_b"].map(truth)
    assert (pairs["label"] == same.astype(int)).all()  # every label now the truth's
    key = (dropped["image_a"], dropped["image_b"])
    assert key not in set(zip(pairs["image_a"], pairs["image_b"], strict=True))
    suspicious = pd.read_parquet(scene / "suspicious.parquet")
    assert not suspicious["flagged"].any()
    subprocess.run(
        [
            *CLI,
            "split",
            "--scenes",
            str(scenes),
            "--landmarks",
            str(landmarks(tmp_path)),
            "--out",
            str(tmp_path / "m"),
        ],
        check=True,
        capture_output=True,
    )
    for s in ("train", "train_flip", "train_megadepth", "test"):
        df = pd.read_parquet(tmp_path / "m" / f"{s}.parquet")
        assert key not in set(zip(df["image_a"], df["image_b"], strict=True))
    card = json.loads((tmp_path / "m" / "card.json").read_text())
    assert card["review"]["total"]["moved_images"] == 2
    assert card["review"]["total"]["dropped_pairs"] == 1
    out = subprocess.run([*CLI, "validate", str(tmp_path / "m")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def landmarks(tmp_path: Path) -> Path:
    path = tmp_path / "landmarks.csv"
    path.write_text("scene,category,split\narch,synth:1,train\n")
    return path


def test_csv_export_import_undo_and_bad_input(scenes: Path, tmp_path: Path) -> None:
    scene = scenes / "arch"
    wrong = sorted(planted(scene))
    csv = tmp_path / "d.csv"
    csv.write_text(
        "scene,kind,image_id,image_a,image_b,decision,direction\n"
        f"arch,image,{wrong[0]},,,move,north\n"
        f"arch,image,{wrong[1]},,,keep,\n"
    )
    out = subprocess.run(
        [*CLI, "review", str(scenes), "--import", str(csv)], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert len(decisions(scene)) == 2
    # the filter votes on the reviewed labels, and a kept image is not flagged again
    subprocess.run([*CLI, "filter", str(scene)], check=True, capture_output=True)
    suspicious = pd.read_parquet(scene / "suspicious.parquet").set_index("image_id")
    assert not suspicious.loc[wrong, "flagged"].any()
    assert suspicious.loc[wrong[0], "direction"] == "north"
    back = tmp_path / "back.csv"
    subprocess.run([*CLI, "review", str(scenes), "--export", str(back)], check=True)
    assert back.read_text().splitlines() == csv.read_text().splitlines()

    # an unknown image: one line naming the row, nothing imported
    bad = tmp_path / "bad.csv"
    bad.write_text(
        "scene,kind,image_id,image_a,image_b,decision,direction\n"
        f"arch,image,{wrong[0]},,,drop,\narch,image,synth:nope,,,keep,\n"
    )
    out = subprocess.run(
        [*CLI, "review", str(scenes), "--import", str(bad)], capture_output=True, text=True
    )
    assert out.returncode == 2 and "line 3" in out.stderr and "synth:nope" in out.stderr
    assert "Traceback" not in out.stderr
    assert set(decisions(scene)["decision"]) == {"move", "keep"}
    bad.write_text(
        "scene,kind,image_id,image_a,image_b,decision,direction\nelsewhere,image,x,,,keep,\n"
    )
    out = subprocess.run(
        [*CLI, "review", str(scenes), "--import", str(bad)], capture_output=True, text=True
    )
    assert out.returncode == 2 and "unknown scene 'elsewhere'" in out.stderr

    # a second server is refused while the first runs; undo removes a decision
    server, address = serve(scenes)
    try:
        out = subprocess.run([*CLI, "review", str(scenes)], capture_output=True, text=True)
        assert out.returncode == 2 and "being written by review" in out.stderr
        session, base = client(address)
        body = {"scene": "arch", "kind": "image", "image_id": wrong[1]}
        answer = session.post(base + "api/undo", json=body, timeout=10).json()
        assert f"image|arch|{wrong[1]}" not in answer["decisions"]
        answer = session.post(
            base + "api/decide", json={**body, "decision": "sideways"}, timeout=10
        )
        assert answer.status_code == 400 and "sideways" in answer.json()["error"]
    finally:
        server.terminate()
        server.wait(10)
    assert list(decisions(scene)["image_id"]) == [wrong[0]]


def test_a_scene_without_the_filter_votes_names_the_command(scenes: Path) -> None:
    (scenes / "arch" / "suspicious.parquet").unlink()
    out = subprocess.run([*CLI, "review", str(scenes)], capture_output=True, text=True)
    assert out.returncode == 2 and "doppel-data mine-pairs" in out.stderr
    assert "Traceback" not in out.stderr


def test_the_page_lets_in_only_its_user(scenes: Path) -> None:
    """As Jupyter's server: a token (URL, then cookie), a Host check, JSON-only POSTs from
    the page's own origin. Each refused request is 403 and changes nothing."""
    scene = scenes / "arch"
    wrong = sorted(planted(scene))
    server, address = serve(scenes)
    try:
        base = address.split("?")[0]
        token = address.split("token=")[1]
        host = base.removeprefix("http://").rstrip("/")
        decide = {"scene": "arch", "kind": "image", "image_id": wrong[0], "decision": "keep"}
        assert requests.get(base, timeout=10).status_code == 403
        assert requests.get(base + "api/items", timeout=10).status_code == 403
        assert requests.get(base + "api/items?token=wrong", timeout=10).status_code == 403
        rebinding = requests.get(
            address, headers={"Host": f"evil.example:{host.split(':')[1]}"}, timeout=10
        )
        assert rebinding.status_code == 403
        session, _ = client(address)
        cookie = session.cookies.get("doppel_review_token")
        assert cookie == token
        set_cookie = requests.get(address, timeout=10).headers["Set-Cookie"]
        assert "HttpOnly" in set_cookie and "SameSite=Strict" in set_cookie
        refused = [
            requests.post(base + "api/decide", json=decide, timeout=10),  # no token
            session.post(
                base + "api/decide",
                data=json.dumps(decide),
                headers={"Content-Type": "text/plain"},
                timeout=10,
            ),  # a form's body
            session.post(
                base + "api/decide",
                json=decide,
                headers={"Origin": "http://evil.example"},
                timeout=10,
            ),
            session.post(
                base + "api/decide", json=decide, headers={"Host": "evil.example"}, timeout=10
            ),
        ]
        assert [r.status_code for r in refused] == [403] * 4
        assert not (scene / "review.parquet").exists()
        ok = session.post(
            base + "api/decide", json=decide, headers={"Origin": f"http://{host}"}, timeout=10
        )
        assert ok.status_code == 200, ok.text
        # a decision without a direction: the listing stays strict JSON
        listing = strict_json(session.get(base + "api/items", timeout=10).text)
        assert listing["decisions"][f"image|arch|{wrong[0]}"] == {
            "decision": "keep",
            "direction": None,
        }
        assert (
            session.get(
                f"http://localhost:{host.split(':')[1]}/api/items?token={token}", timeout=10
            ).status_code
            == 200
        )
    finally:
        server.terminate()
        server.wait(10)


def test_strict_json_has_no_nan() -> None:
    import numpy as np

    from doppel_data.stages.review.server import strict

    value = {"a": float("nan"), "b": [np.float64("inf"), np.int64(3)], "c": "x", "d": None}
    assert strict(value) == {"a": None, "b": [None, 3], "c": "x", "d": None}
    json.dumps(strict(value), allow_nan=False)


def test_flagged_photos_come_with_the_filters_reason(mined_scene: Path) -> None:
    """The person deciding sees the evidence: the rule, the neighbours' sides, and how much
    the photo matches the other side against its own."""
    from doppel_data.stages.review import catalog

    queue = catalog.items(catalog.load(mined_scene.parent), 2)
    votes = pd.read_parquet(mined_scene / "suspicious.parquet").set_index("image_id")
    shown = [it["image_id"] for it in queue if it["kind"] == "image"]
    images = [it for it in queue if it["kind"] == "image"]
    flagged = {it["image_id"]: it for it in images if votes.loc[it["image_id"], "flagged"]}
    assert set(flagged) == planted(mined_scene)
    # most doubtful first: the flagged, then photos kept with a doubt of 0.1 or more
    doubts = [(bool(votes.loc[i, "flagged"]), votes.loc[i, "doubt"]) for i in shown]
    assert doubts == sorted(doubts, reverse=True)
    assert shown[: len(flagged)] == list(flagged)
    assert all(d >= catalog.DOUBT_SHOWN for f, d in doubts if not f)
    for image_id, it in flagged.items():
        row = votes.loc[image_id]
        other = row["other_direction"]
        doubt = f"(misfiled with probability {row['doubt']:.2f})"
        assert it["reason"].startswith(f"flagged by the evidence rule {doubt}; neighbours: ")
        assert f"matches {other} {row['other_matches']:.0f} a pair vs " in it["reason"]
        assert (
            f"{row['direction']} {row['own_matches']:.0f} (score {row['score']:.1f})"
            in it["reason"]
        )


def test_a_pair_comes_with_where_its_inliers_fall(mined_scene: Path) -> None:
    """A pair to check shows its counts and its evidence (coverage, conflict) as mine-pairs
    wrote them; a pair without evidence (adopted) shows none rather than a made-up figure."""
    from doppel_data.stages.review import catalog

    data = catalog.load(mined_scene.parent)
    pairs = pd.read_parquet(mined_scene / "pairs.parquet").set_index(["image_a", "image_b"])
    shown = [it for it in catalog.items(data, 3) if it["kind"] == "pair"]
    assert len(shown) == 6
    for it in shown:
        row = pairs.loc[(it["image_a"], it["image_b"])]
        assert it["n_inliers"] == row["n_inliers"]
        assert it["coverage"] == pytest.approx(row["coverage"])
        assert it["conflict"] == pytest.approx(row["conflict"])
    d = data["arch"]
    d.pairs = d.pairs.assign(coverage=float("nan"), conflict=float("nan"))
    shown = [it for it in catalog.items(data, 3) if it["kind"] == "pair"]
    assert all(it["coverage"] is None and it["conflict"] is None for it in shown)
