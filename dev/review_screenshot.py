"""Take docs/review.png: the review page on a synth scene with planted mislabels.

    python dev/review_screenshot.py [--out docs/review.png]

Needs the Debian packages chromium and chromium-driver (dev/test.sh installs them).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from PIL import Image

from doppel_data.stages.mine_pairs import runner as mine
from doppel_data.stages.sources import synth
from tests.browser import chromium


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("docs/review.png"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scenes = Path(tmp) / "scenes"
        cfg = synth.SynthConfig(scene="arch", seed=1, views=6, mislabel=2, difficulty=0.0)
        mine.run(mine.MineConfig(), synth.run(cfg, scenes))
        server = subprocess.Popen(
            [sys.executable, "-m", "doppel_data.cli", "review", str(scenes)],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            address = server.stdout.readline().strip()
            with chromium(Path(tmp) / "profile") as browser:
                browser.get(address)
                loaded = (
                    "return document.images.length > 1 && Array.from(document.images)"
                    ".every(i => i.complete && i.naturalWidth > 0);"
                )
                browser.wait(lambda: browser.run(loaded))
                shot = browser.screenshot(args.out.resolve())
        finally:
            server.terminate()
            server.wait(10)
    with Image.open(shot) as im:  # 256 colours: a third of the size, the same to read
        im.convert("RGB").quantize(256).save(shot, optimize=True)
    print(args.out)


if __name__ == "__main__":
    main()
