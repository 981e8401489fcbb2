"""Reading the bucket's metadata: ``categories.json``, the image index, a scene's
``subcats.json`` and ``raw_metadata.json``.

The index and ``categories.json`` are documented and checked strictly (a missing column is one
line, exit 2). ``raw_metadata.json`` is not documented: it is read leniently, as the Commons
API's ``imageinfo`` (``extmetadata``, ``commonmetadata``) and a ``pageid`` wherever they are
found in an image's entry, and a file that does not parse gives nothing, never a failure.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from doppel_data.bucket.layout import INDEX_COLUMNS, category_key, name_key
from doppel_data.errors import UsageError

log = logging.getLogger(__name__)

MAX_DEPTH = 5  # how deep an entry of raw_metadata.json is searched


def _json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UsageError(f"{what}: not JSON ({e})") from None


def read_categories(path: Path) -> dict[str, int]:
    """Category name (underscores) -> scene id."""
    data = _json(path, "metadata/categories.json")
    if not isinstance(data, dict):
        raise UsageError("metadata/categories.json: not an object of name -> scene id")
    out: dict[str, int] = {}
    for name, value in data.items():
        try:
            out[str(name)] = int(value)
        except (TypeError, ValueError):
            continue  # one odd entry must not stop the rest
    return out


def resolve(ref: str, categories: dict[str, int]) -> tuple[int, str]:
    """(scene id, category name) of a scene id or a category name (spaces or underscores)."""
    ref = ref.strip()
    if ref.isdigit():
        scene_id = int(ref)
        names = sorted(n for n, i in categories.items() if i == scene_id)
        if not names:
            raise UsageError(f"scene id {scene_id} is not in metadata/categories.json")
        return scene_id, names[0]
    name = category_key(ref)
    if name not in categories:
        raise UsageError(
            f"{ref!r} is not a MegaScenes category (metadata/categories.json; names are "
            "Commons category names, e.g. Arc_de_Triomphe_de_l'Étoile)"
        )
    return categories[name], name


def check_index(path: Path, columns: tuple[str, ...] = INDEX_COLUMNS) -> None:
    """Refuse an index without the documented columns, or a file that is not parquet."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        names = set(pq.read_schema(path).names)
    except (pa.ArrowInvalid, OSError) as e:
        raise UsageError(f"metadata/images_index.parquet: not a parquet file ({e})") from None
    missing = [c for c in columns if c not in names]
    if missing:
        raise UsageError(
            f"metadata/images_index.parquet lacks the documented columns {', '.join(missing)}"
        )


def index_rows(path: Path, category: str) -> Any:
    """The index's rows of one scene (a pyarrow table), read with a filter on ``cat``."""
    import pyarrow.parquet as pq

    check_index(path)
    return pq.read_table(path, columns=list(INDEX_COLUMNS), filters=[("cat", "==", category)])


@dataclass(kw_only=True)
class Subcategories:
    """A scene's ``subcats.json``: the main category and its graph of direct subcategories."""

    main: str
    graph: dict[str, list[str]] = field(default_factory=dict)


def read_subcats(path: Path | None, main: str) -> Subcategories:
    """The graph; a scene without the file (no subcategory) has the main category alone."""
    if path is None:
        return Subcategories(main=main)
    data = _json(path, "subcats.json")
    graph = data.get("graph") if isinstance(data, dict) else None
    if not isinstance(graph, dict):
        raise UsageError("subcats.json: no 'graph' of category -> subcategories")
    clean = {str(k): [str(s) for s in v] for k, v in graph.items() if isinstance(v, list)}
    return Subcategories(main=str(data.get("main_category") or main), graph=clean)


@dataclass(kw_only=True)
class PhotoMetadata:
    """What ``raw_metadata.json`` says of one photo, where it says it."""

    page_id: int | None = None
    artist: str | None = None
    commonmetadata: list[dict[str, Any]] | None = None


def read_raw_metadata(path: Path | None) -> dict[str, PhotoMetadata]:
    """File (by :func:`~doppel_data.bucket.layout.name_key`) -> what was found; {} when the
    file is absent or unreadable. The published file is the Commons API's output kept in
    batches, ``{"elements": [{"<pageid>": page, ...}, ...]}``, each page named by its
    ``title`` (``File:<name with spaces>``); one key per file (the README's shape) is read
    too."""
    if path is None or not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        log.warning("%s: not JSON (%s); no authors or positions from it", path, e)
        return {}
    if not isinstance(data, dict):
        return {}
    elements = data.get("elements")
    if isinstance(elements, list):
        pages = [p for e in elements if isinstance(e, dict) for p in e.values()]
        titled = [p for p in pages if isinstance(p, dict) and isinstance(p.get("title"), str)]
        return {name_key(p["title"]): _photo(p) for p in titled}
    return {name_key(str(k)): _photo(v) for k, v in data.items()}


def _photo(entry: Any) -> PhotoMetadata:
    ext = _find(entry, "extmetadata")
    common = _find(entry, "commonmetadata")
    page_id = _find(entry, "pageid")
    artist = ext.get("Artist") if isinstance(ext, dict) else None
    return PhotoMetadata(
        page_id=int(page_id) if isinstance(page_id, int | str) and str(page_id).isdigit() else None,
        artist=artist.get("value") if isinstance(artist, dict) else artist,
        commonmetadata=common if isinstance(common, list) else None,
    )


def _find(obj: Any, key: str, depth: int = 0) -> Any:
    """The first value of ``key`` in nested objects and lists, breadth first by level."""
    if depth > MAX_DEPTH:
        return None
    if isinstance(obj, dict):
        if key in obj:
            return obj[key]
        children = list(obj.values())
    elif isinstance(obj, list):
        children = obj
    else:
        return None
    for child in children:
        found = _find(child, key, depth + 1)
        if found is not None:
            return found
    return None
