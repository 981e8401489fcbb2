"""A MegaScenes scene's photos, labelled by the crawl's rules over its subcategory graph, and
their images.parquet rows: what the ``megascenes`` import and ``megadepth --megascenes`` both
make of a photo.

The graph of ``subcats.json`` is walked breadth-first from the main category, as the crawl
walks Commons; each category gets its own label from its name (or none, for the categories
:mod:`doppel_data.labels.subjects` excludes) or inherits its parents' one
(:func:`doppel_data.web.walk.label_tree`, the crawl's own function). A photo filed in two
subcategories with different labels gets none, as in the crawl.
"""

from __future__ import annotations

from collections import deque
from typing import Any
from urllib.parse import quote

from doppel_data.bucket.layout import COMMONS_FILE, name_key, photo
from doppel_data.bucket.metadata import PhotoMetadata, Subcategories
from doppel_data.images.decode import RASTER_MIMES
from doppel_data.labels.exif import camera_columns, from_mediawiki
from doppel_data.scene import schemas
from doppel_data.web.names import plain_text
from doppel_data.web.walk import CategoryNode, label_tree

MIMES = {f".{ext}": mime for mime, ext in RASTER_MIMES.items()} | {".jpeg": "image/jpeg"}


def category_nodes(subcats: Subcategories, present: set[str]) -> list[CategoryNode]:
    """Every category reached from the main one (breadth first, each once), labelled; a
    subcategory of the index missing from the graph hangs under the main category."""
    ids: dict[str, int] = {subcats.main: 0}
    nodes = [CategoryNode(page_id=0, title=subcats.main, depth=0, parent_id=None)]
    edges: list[tuple[int, int]] = []
    queue = deque([nodes[0]])
    while queue:
        node = queue.popleft()
        for child in subcats.graph.get(node.title, []):
            if child not in ids:
                ids[child] = len(nodes)
                nodes.append(
                    CategoryNode(
                        page_id=ids[child],
                        title=child,
                        depth=node.depth + 1,
                        parent_id=node.page_id,
                    )
                )
                queue.append(nodes[-1])
            if ids[child] != node.page_id:
                edges.append((node.page_id, ids[child]))
    for name in sorted(present - set(ids)):
        ids[name] = len(nodes)
        nodes.append(CategoryNode(page_id=ids[name], title=name, depth=1, parent_id=0))
        edges.append((0, ids[name]))
    for node in nodes:  # label_tree reads titles as the wiki writes them
        node.title = node.title.replace("_", " ")
    label_tree(nodes, edges, overrides={})
    return nodes


def photo_label(subcats: list[str], labels: dict[str, CategoryNode]) -> tuple[Any, Any]:
    """(label, rule) of a photo from the subcategories it is filed in."""
    found: dict[str, str] = {}
    for sub in sorted(subcats):
        node = labels.get(sub.replace("_", " "))
        if node is not None and node.label:
            found.setdefault(node.label, f"Category:{node.title}: {node.rule}")
    if len(found) == 1:
        return next(iter(found.items()))
    if found:
        return None, "conflicting labels: " + "; ".join(found.values())
    return None, None


def image_row(
    scene: str,
    scene_id: int,
    entries: list[dict[str, Any]],
    labels: dict[str, CategoryNode],
    meta: PhotoMetadata,
    geometry: bool,
) -> dict[str, Any]:
    """The images.parquet row of one photo (its index rows, one per subcategory)."""
    first = entries[0]
    file = name_key(first["image_name"]) if first["image_name"] else photo(first["image"])[1]
    subcats = sorted({e["subcat"] for e in entries})
    label, rule = photo_label(subcats, labels)
    suffix = "." + file.rsplit(".", 1)[-1].lower() if "." in file else ""
    row: dict[str, Any] = {name: None for name in schemas.IMAGES.names}
    row.update(
        scene=scene,
        image_id=f"commons:{meta.page_id}" if meta.page_id else f"megascenes:{scene_id}/{file}",
        page_id=meta.page_id,
        title=f"File:{file.replace('_', ' ')}",
        mime=MIMES.get(suffix),
        width=first["width"],
        height=first["height"],
        description_url=COMMONS_FILE + quote(file.replace(" ", "_")),
        categories=[f"Category:{s.replace('_', ' ')}" for s in subcats],
        direction=label,
        direction_rule=rule,
        license=plain_text(first["license_short_name"]) or plain_text(first["license_id"]),
        license_url=plain_text(first["license_url"]),
        artist=plain_text(meta.artist),
        status="skipped",
    )
    if geometry:
        row.update(camera_columns(from_mediawiki(meta.commonmetadata)))
    return row
