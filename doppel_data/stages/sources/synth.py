"""``doppel-data synth``: a synthetic doppelganger scene with known ground truth.

A building whose north and south facades share a repeated upper frieze but differ below (as
the Arc de Triomphe's sculptures do), photographed several times per facade with perspective,
scale and lighting changes. Same-facade pairs match everywhere, opposite-facade pairs match
on the frieze only: hard negatives. ``mislabel`` files K images under the wrong direction
(``true_direction`` keeps the truth) for the mislabel filter to find. Deterministic for a seed.
"""

from __future__ import annotations

import hashlib
import io
import logging
from pathlib import Path

import numpy as np
import pyarrow as pa
from PIL import Image, ImageDraw, ImageEnhance, ImageFilter

from doppel_data.images.hashes import dhash_hex
from doppel_data.labels.exif import camera_columns, from_image_bytes, gps_exif
from doppel_data.labels.geo import destination, label_rows, log_labels
from doppel_data.labels.poses import horizontal_fov
from doppel_data.progress import progress_bar
from doppel_data.scene import schemas
from doppel_data.scene.files import write_bytes_atomic, write_table
from doppel_data.scene.folder import Scene
from doppel_data.stages.sources.config import SynthConfig

log = logging.getLogger(__name__)

FACADE_W, FACADE_H = 960, 720
FACADES = ("north", "south")


def _pattern(rng: np.random.Generator, w: int, h: int, n: int) -> Image.Image:
    """Random shapes with varied grey levels: plenty of SIFT keypoints."""
    base = int(rng.integers(60, 200))
    im = Image.new("L", (w, h), base)
    draw = ImageDraw.Draw(im)
    for _ in range(n):
        x, y = rng.integers(0, w), rng.integers(0, h)
        r = int(rng.integers(4, max(5, min(w, h) // 6)))
        fill = int(rng.integers(0, 256))
        box = [int(x - r), int(y - r), int(x + r), int(y + r)]
        kind = rng.integers(0, 3)
        if kind == 0:
            draw.ellipse(box, fill=fill)
        elif kind == 1:
            draw.rectangle(box, fill=fill)
        else:
            draw.polygon(
                [(int(x), int(y - r)), (int(x - r), int(y + r)), (int(x + r), int(y + r))],
                fill=fill,
            )
    return im


def shared_share(difficulty: float) -> float:
    """The share of a facade's height that both facades have in common (the frieze)."""
    return 0.4 + 0.3 * difficulty


def facades(seed: int, difficulty: float = 0.0) -> dict[str, Image.Image]:
    """North and south facades: the same frieze on top, different reliefs below. With
    ``difficulty``, the frieze is taller and repeats less (so it matches better), and part of
    the lower reliefs is the same on both facades."""
    rng = np.random.default_rng(seed)
    repeats = max(1, round(4 - 3 * difficulty))  # a repeated frieze matches less well
    tile_w = FACADE_W // repeats
    tile = _pattern(rng, tile_w, int(FACADE_H * shared_share(difficulty)), 60 * 4 // repeats)
    frieze = Image.new("L", (FACADE_W, tile.height))
    for k in range(repeats):
        frieze.paste(tile, (k * tile_w, 0))
    lows = _lower_reliefs(rng, FACADE_H - tile.height, difficulty)
    out = {}
    for name, low in zip(FACADES, lows, strict=True):
        im = Image.new("L", (FACADE_W, FACADE_H))
        im.paste(frieze, (0, 0))
        im.paste(low, (0, tile.height))
        out[name] = im.convert("RGB")
    return out


def _lower_reliefs(rng: np.random.Generator, height: int, difficulty: float) -> list[Image.Image]:
    """Each facade's lower part: independent at difficulty 0; otherwise the second is the
    first with cells of a 4x2 grid repainted, each with chance ``1 - 0.75 * difficulty``."""
    first = _pattern(rng, FACADE_W, height, 220)
    if not difficulty:
        return [first, _pattern(rng, FACADE_W, height, 220)]
    second = first.copy()
    cw, ch = FACADE_W // 4, height // 2
    for i in range(4):
        for j in range(2):
            if rng.random() < 1 - 0.75 * difficulty:
                second.paste(_pattern(rng, cw, ch, 30), (i * cw, j * ch))
    return [first, second]


def _homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The 8 coefficients that map output (dst) points back to input (src) points."""
    rows, rhs = [], []
    for (x, y), (u, v) in zip(dst, src, strict=True):
        rows.append([x, y, 1, 0, 0, 0, -u * x, -u * y])
        rows.append([0, 0, 0, x, y, 1, -v * x, -v * y])
        rhs.extend([u, v])
    return np.linalg.solve(np.array(rows, float), np.array(rhs, float))


def render(
    facade: Image.Image, rng: np.random.Generator, width: int, difficulty: float = 0.0
) -> Image.Image:
    """One photo: the facade under a random perspective, scale and light, on clutter; with
    ``difficulty``, closer and off-centre views, so that two photos overlap in part only."""
    height = width * 3 // 4
    scale = rng.uniform(0.65, 0.95)
    if difficulty:  # (difficulty 0 draws exactly what it always drew)
        scale *= 1 + difficulty * rng.uniform(0.0, 1.2)
    sx, sy = 0.08 + 0.35 * difficulty, 0.05 + 0.2 * difficulty
    w, h = width * scale, width * scale * FACADE_H / FACADE_W
    cx, cy = (
        width / 2 + rng.uniform(-sx, sx) * width,
        height / 2 + rng.uniform(-sy, sy) * height,
    )
    yaw = rng.uniform(-1, 1) * (0.25 + 0.3 * difficulty)  # the near side looks taller
    left, right = 1 + yaw, 1 - yaw
    dst = np.array(
        [
            [cx - w / 2, cy - h / 2 * left],
            [cx + w / 2, cy - h / 2 * right],
            [cx + w / 2, cy + h / 2 * right],
            [cx - w / 2, cy + h / 2 * left],
        ]
    )
    dst += rng.normal(0, 0.01 * width, dst.shape)
    src = np.array([[0, 0], [FACADE_W, 0], [FACADE_W, FACADE_H], [0, FACADE_H]], float)
    coeffs = _homography(src, dst)
    background = _pattern(rng, width, height, 40).convert("RGB").filter(ImageFilter.GaussianBlur(3))
    warped = facade.transform(
        (width, height), Image.Transform.PERSPECTIVE, tuple(coeffs), Image.Resampling.BILINEAR
    )
    mask = Image.new("L", facade.size, 255).transform(
        (width, height), Image.Transform.PERSPECTIVE, tuple(coeffs), Image.Resampling.BILINEAR
    )
    photo = Image.composite(warped, background, mask)
    photo = ImageEnhance.Brightness(photo).enhance(rng.uniform(0.7, 1.3))
    photo = ImageEnhance.Contrast(photo).enhance(rng.uniform(0.8, 1.2))
    noise = rng.normal(0, 4, (height, width, 3))
    return Image.fromarray(np.clip(np.asarray(photo, float) + noise, 0, 255).astype(np.uint8))


def run(config: SynthConfig, scene: Scene) -> Path:
    """Render the scene into its folder ``out/<scene>``; returns the scene folder."""
    scene_dir = scene.root
    rng = np.random.default_rng(config.seed)
    fronts = [facades(config.seed * 1000 + b, config.difficulty) for b in range(config.buildings)]
    per_building = config.views * len(FACADES)
    n = per_building * config.buildings
    if not 0 <= config.mislabel <= n:
        from doppel_data.errors import UsageError

        raise UsageError(f"--mislabel {config.mislabel}: the scene has only {n} images")
    wrong = set(rng.choice(n, size=config.mislabel, replace=False).tolist())
    places = np.random.default_rng([config.seed, 20])  # its own draws: renders stay the same
    rows = []
    with progress_bar("rendering", total=n) as advance:
        for k in range(n):
            building, j = divmod(k, per_building)
            truth = FACADES[j // config.views]
            photo = render(fronts[building][truth], rng, config.width, config.difficulty)
            camera = _camera(config, truth, places)
            buf = io.BytesIO()
            exif = gps_exif(*camera, focal_35mm=FOCAL_35MM) if camera else b""
            photo.save(buf, "JPEG", quality=92, exif=exif)
            data = buf.getvalue()
            sha1 = hashlib.sha1(data).hexdigest()
            rel = f"images/{config.scene}_{k:03d}.jpg"
            write_bytes_atomic(scene_dir / rel, data)
            label = FACADES[1 - FACADES.index(truth)] if k in wrong else truth
            row = _row(config, k, sha1, rel, photo.size, len(data), label, truth)
            row |= {"local_bytes": len(data), "dhash": dhash_hex(data)}
            if camera:
                row |= camera_columns(from_image_bytes(data))
                row["camera_fov"] = horizontal_fov(*photo.size, FOCAL_35MM)
            rows.append(row)
            advance(1)
    log_labels(label_rows(rows, config), config)
    schema = schemas.IMAGES.append(pa.field("true_direction", pa.string()))
    write_table(pa.Table.from_pylist(rows, schema=schema), Scene(scene_dir).images)
    log.info("rendered %d images (%d mislabeled) into %s", n, len(wrong), scene_dir)
    return scene_dir


# where cameras stand ("apart"): within 30 degrees of their facade's normal (the dead zone
# starts at 45 - 15), 40 to 200 m away, looking back at the building within 20 degrees
FACING = {"north": 0.0, "south": 180.0}
FOCAL_35MM = 35.0  # the renders' lens, written to their EXIF: 54 degrees across
# "street": a 30 m stretch (east-west) of a 4 m wide street; the north facade is the
# building on its north side, seen by cameras looking north within 8 degrees, and so on
STREET_LENGTH, STREET_WIDTH, STREET_TURN = 30.0, 4.0, 8.0


def _camera(
    config: SynthConfig, truth: str, rng: np.random.Generator
) -> tuple[float, float, float] | None:
    """(lat, lon, heading) of the camera of a render of the ``truth`` facade, or None when
    the landmark has no position (no EXIF then)."""
    landmark = config.landmark()
    if landmark is None:
        return None
    if config.layout == "street":
        east = rng.uniform(-STREET_LENGTH / 2, STREET_LENGTH / 2)
        north = rng.uniform(-STREET_WIDTH / 2, STREET_WIDTH / 2)
        lat, lon = destination(*destination(*landmark, 90.0, east), 0.0, north)
        return lat, lon, (FACING[truth] + rng.uniform(-STREET_TURN, STREET_TURN)) % 360
    bearing = (FACING[truth] + rng.uniform(-30, 30)) % 360
    lat, lon = destination(*landmark, bearing, rng.uniform(40, 200))
    return lat, lon, ((bearing + 180 + rng.uniform(-20, 20)) % 360)


def _row(
    config: SynthConfig,
    k: int,
    sha1: str,
    rel: str,
    size: tuple[int, int],
    nbytes: int,
    label: str,
    truth: str,
) -> dict:
    w, h = size
    return {
        "scene": config.scene,
        "image_id": f"synth:{config.scene}:{k}",
        "page_id": None,
        "title": f"{config.scene} {truth} view {k}",
        "sha1": sha1,
        "mime": "image/jpeg",
        "width": w,
        "height": h,
        "size_bytes": nbytes,
        "url": None,
        "thumb_url": None,
        "description_url": None,
        "local_path": rel,
        "local_width": w,
        "local_height": h,
        "categories": [f"{truth} facade"],
        "direction": label,
        "direction_rule": "synth" if label == truth else "synth: planted mislabel",
        "license": "CC0",
        "license_url": None,
        "artist": "doppel-data synth",
        "status": "ok",
        "reason": None,
        "true_direction": truth,
    }
