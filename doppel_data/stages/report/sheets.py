"""Sheets of pairs with their verified matches drawn, and of flagged images with neighbours."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from PIL import Image, ImageDraw

from doppel_data.colmap.database import Database
from doppel_data.images.drawing import matches_tile, thumbnail
from doppel_data.scene.folder import Scene, parse_manifest_path

ROW_H = 220


def pair_sheet(rows: pd.DataFrame, data_root: Path, title: str, out: Path) -> str | None:
    """One row per pair: both images, lines between verified matches, a caption."""
    if rows.empty:
        return None
    tiles = []
    for r in rows.itertuples(index=False):
        root, scene, local_a = parse_manifest_path(r.path_a)
        local_b = parse_manifest_path(r.path_b)[2]
        pts = Database(Scene(data_root / root / scene).database).inlier_points(local_a, local_b)
        pair = matches_tile(data_root / r.path_a, data_root / r.path_b, pts, ROW_H)
        tile = Image.new("RGB", (pair.width, ROW_H + 24), "white")
        tile.paste(pair, (0, 0))
        label = "positive" if r.label == 1 else "negative"
        caption = (
            f"{r.scene} | {label} ({r.source}) | {r.n_inliers} verified, "
            f"{r.n_raw_matches} raw, {r.n_kp_a}/{r.n_kp_b} keypoints"
        )
        ImageDraw.Draw(tile).text((4, ROW_H + 6), caption, fill="black")
        tiles.append(tile)
    return _stack(tiles, title, out)


def _stack(tiles: list[Image.Image], title: str, out: Path) -> str:
    width = max(t.width for t in tiles)
    sheet = Image.new("RGB", (width, 30 + sum(t.height + 8 for t in tiles)), "white")
    ImageDraw.Draw(sheet).text((6, 8), title, fill="black")
    y = 30
    for t in tiles:
        sheet.paste(t, (0, y))
        y += t.height + 8
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out, compress_level=1)  # photos barely compress: level 6 took 5x as long
    return out.name


def flagged_sheet(data_root: Path, scenes: list[str], out: Path, max_images: int = 8) -> str | None:
    """Images the mislabel filter flagged, each beside the neighbours that out-voted it."""
    tiles: list[Image.Image] = []
    for scene in scenes:
        folder = Scene(data_root / "scenes" / scene)
        scene_dir = folder.root
        if not folder.suspicious.is_file() or len(tiles) >= max_images:
            continue
        suspicious = pd.read_parquet(folder.suspicious)
        if "neighbours" not in suspicious:
            continue
        images = folder.read_images().drop_duplicates("image_id")
        local = dict(zip(images["image_id"], images["local_path"], strict=True))
        direction = dict(zip(suspicious["image_id"], suspicious["direction"], strict=True))
        for r in suspicious[suspicious["flagged"]].itertuples(index=False):
            ids = [r.image_id, *list(r.neighbours)[:5]]
            thumbs = [thumbnail(scene_dir / local[i], 140)[0] for i in ids if i in local]
            tile = Image.new("RGB", (sum(t.width + 4 for t in thumbs), 140 + 24), "white")
            x = 0
            draw = ImageDraw.Draw(tile)
            for i, t in zip(ids, thumbs, strict=False):
                tile.paste(t, (x, 0))
                mark = "FLAGGED " if i == r.image_id else ""
                color = "red" if i == r.image_id else "black"
                draw.text((x + 2, 144), f"{mark}{direction.get(i)}", fill=color)
                x += t.width + 4
            tiles.append(tile)
            if len(tiles) >= max_images:
                break
    if not tiles:
        return None
    return _stack(
        tiles, "images flagged by the mislabel filter (first) and their nearest neighbours", out
    )
