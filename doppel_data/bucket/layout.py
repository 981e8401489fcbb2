"""Where things are in the MegaScenes bucket, and how its image paths name a photo.

A scene id N lives in the folder ``AAA/BBB`` of its zero-padded six digits. The index's
``image`` column and a database's image names are relative paths whose prefix is not
documented: ``commons/<subcat>/0/pictures/<file>``, ``<subcat>/0/pictures/<file>`` and
``0/pictures/<file>`` all occur in what is described, so a photo is matched by its
subcategory (when the path carries one) and its file name, whatever the prefix.
"""

from __future__ import annotations

import os
import re
import unicodedata
from pathlib import PurePosixPath

HTTPS_ROOT = "https://megascenes.s3.us-west-2.amazonaws.com/"
S3_REGION = "us-west-2"


def s3_endpoint(root: str) -> str:
    """The HTTPS endpoint an ``s3://bucket/...`` root is read through (``AWS_ENDPOINT_URL_S3``
    or ``AWS_ENDPOINT_URL`` where set, as the AWS tools take them): what is asked to see
    whether the bucket can be reached at all."""
    endpoint = os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL")
    bucket = root.removeprefix("s3://").split("/", 1)[0]
    return endpoint or f"https://{bucket}.s3.{S3_REGION}.amazonaws.com/"


CATEGORIES = "metadata/categories.json"
INDEX = "metadata/images_index.parquet"
INDEX_COLUMNS = (
    "cat",
    "subcat",
    "image",
    "image_name",
    "width",
    "height",
    "license_id",
    "license_url",
    "license_short_name",
    "usage_terms",
)
COMMONS_FILE = "https://commons.wikimedia.org/wiki/File:"


def scene_folder(scene_id: int) -> str:
    """``1234`` -> ``001/234``."""
    digits = f"{scene_id:06d}"
    return f"{digits[:3]}/{digits[3:]}"


def subcats_key(scene_id: int) -> str:
    return f"metadata/subcat/{scene_folder(scene_id)}/subcats.json"


def raw_metadata_key(scene_id: int, subcat: str) -> str:
    return f"images/{scene_folder(scene_id)}/commons/{subcat}/raw_metadata.json"


def picture_key(scene_id: int, subcat: str, file: str) -> str:
    """A picture's key: the bucket names it with underscores, as COLMAP does."""
    return f"images/{scene_folder(scene_id)}/commons/{name_key(subcat)}/0/pictures/{name_key(file)}"


def database_key(scene_id: int) -> str:
    """The database without descriptors; ``databases/descriptors/`` is never read."""
    return f"databases/main/{scene_folder(scene_id)}/database.db"


def name_key(name: str) -> str:
    """The one name of a file across MegaScenes' sources: the index's ``image_name`` and
    ``image`` (spaces), the bucket's keys and COLMAP's image names (underscores), and
    ``raw_metadata.json``'s titles (``File:`` and spaces). Spaces become underscores and the
    Unicode is NFC, because the same accented letter comes in two byte forms between them."""
    name = name.rsplit("/", 1)[-1]
    if name[:5].lower() == "file:":
        name = name[5:]
    return unicodedata.normalize("NFC", name).replace(" ", "_")


def photo(path: str) -> tuple[str | None, str]:
    """(subcategory or None, file) of an image path, whatever its prefix, both by
    :func:`name_key`: how an index row, a bucket key and a database name find each other."""
    parts = PurePosixPath(path.replace("\\", "/")).parts
    if len(parts) >= 4 and parts[-3:-1] == ("0", "pictures"):
        return name_key(parts[-4]), name_key(parts[-1])
    return None, name_key(parts[-1]) if parts else ""


_KEY = re.compile(r"images/\d{3}/\d{3}/.+$")


def bucket_key(address: str) -> str:
    """The key of a bucket file from its address (a URL of any root, or the key itself)."""
    found = _KEY.search(address)
    return found.group(0) if found else address


def category_key(name: str) -> str:
    """A category name as the bucket spells it: underscores, no ``Category:``."""
    name = name.strip()
    if name.lower().startswith("category:"):
        name = name[len("category:") :]
    name = name.strip().replace(" ", "_")
    return name[:1].upper() + name[1:]


def scene_name(ref: str) -> str:
    """The folder of a scene named by ``ref`` (an id or a category, as the user wrote it):
    ``megascenes_<id>`` for an id, else a slug of the category. The import and
    ``megadepth --megascenes`` name a scene alike."""
    from doppel_data.web.names import slug

    ref = ref.strip()
    return f"megascenes_{int(ref)}" if ref.isdigit() else slug(category_key(ref))
