"""MLCommons Croissant metadata (``croissant.json``) for a folder of pair manifests.

Croissant is what dataset hubs and the NeurIPS datasets track read: the dataset's name,
licenses, citation and creators, its files with their sha256, and one record set per manifest
set whose fields say where each column comes from. Written beside the manifests by ``split``
and beside the copied manifests of every export.
"""

from __future__ import annotations

import datetime
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from doppel_data.scene.checksums import sha256_file
from doppel_data.scene.files import write_json

FILE = "croissant.json"
CONFORMS_TO = "http://mlcommons.org/croissant/1.0"

# the @context every Croissant 1.0 file carries (from the specification)
CONTEXT: dict[str, Any] = {
    "@language": "en",
    "@vocab": "https://schema.org/",
    "citeAs": "cr:citeAs",
    "column": "cr:column",
    "conformsTo": "dct:conformsTo",
    "cr": "http://mlcommons.org/croissant/",
    "rai": "http://mlcommons.org/croissant/RAI/",
    "data": {"@id": "cr:data", "@type": "@json"},
    "dataType": {"@id": "cr:dataType", "@type": "@vocab"},
    "dct": "http://purl.org/dc/terms/",
    "examples": {"@id": "cr:examples", "@type": "@json"},
    "extract": "cr:extract",
    "field": "cr:field",
    "fileProperty": "cr:fileProperty",
    "fileObject": "cr:fileObject",
    "fileSet": "cr:fileSet",
    "format": "cr:format",
    "includes": "cr:includes",
    "isLiveDataset": "cr:isLiveDataset",
    "jsonPath": "cr:jsonPath",
    "key": "cr:key",
    "md5": "cr:md5",
    "parentField": "cr:parentField",
    "path": "cr:path",
    "recordSet": "cr:recordSet",
    "references": "cr:references",
    "regex": "cr:regex",
    "repeated": "cr:repeated",
    "replace": "cr:replace",
    "sc": "https://schema.org/",
    "separator": "cr:separator",
    "source": "cr:source",
    "subField": "cr:subField",
    "transform": "cr:transform",
    "samplingRate": "cr:samplingRate",
    "equivalentProperty": "cr:equivalentProperty",
}

CITATION = (
    "@inproceedings{cai2023doppelgangers, title={Doppelgangers: Learning to Disambiguate "
    "Images of Similar Structures}, author={Cai, Ruojin and Tung, Joseph and Wang, Qianqian "
    "and Averbuch-Elor, Hadar and Hariharan, Bharath and Snavely, Noah}, booktitle={ICCV}, "
    "year={2023}}"
)

DESCRIPTION = (
    "Pairs of photos of landmarks: positives show the same side, negatives (doppelgangers) "
    "show distinct but similar sides, after Cai et al., ICCV 2023. Built with doppel-data "
    "from Wikimedia Commons (and MegaDepth); every photo keeps its author and license."
)

# what each manifest column holds, for the fields' descriptions
COLUMNS = {
    "pair_id": "Stable id of the pair (scene and both image ids).",
    "split": "train or test.",
    "set": "train, train_flip, train_megadepth or test.",
    "scene": "The landmark (scene) the pair comes from.",
    "image_a": "Id of the first image (commons:<pageid>, megadepth:..., synth:...).",
    "image_b": "Id of the second image.",
    "path_a": "Path of the first image, relative to the dataset root.",
    "path_b": "Path of the second image, relative to the dataset root.",
    "file_a": "The first image's file inside this export (a row of credits.csv).",
    "file_b": "The second image's file inside this export (a row of credits.csv).",
    "sha1_a": "sha1 of the first image file.",
    "sha1_b": "sha1 of the second image file.",
    "label": "1: the same side of the landmark (positive); 0: a doppelganger (negative).",
    "n_raw_matches": "Putative SIFT matches (COLMAP).",
    "n_inliers": "Geometrically verified SIFT matches (COLMAP).",
    "n_kp_a": "SIFT keypoints of the first image.",
    "n_kp_b": "SIFT keypoints of the second image.",
    "source": "natural, flip (a mirrored negative or its positive) or megadepth.",
    "flipped": "Which image is mirrored: a, b, or empty for none.",
}


def _data_type(t: pa.DataType) -> str:
    if pa.types.is_integer(t):
        return "sc:Integer"
    if pa.types.is_floating(t):
        return "sc:Float"
    if pa.types.is_boolean(t):
        return "sc:Boolean"
    return "sc:Text"


def _record_set(name: str, file_id: str, schema: pa.Schema) -> dict[str, Any]:
    fields = [
        {
            "@type": "cr:Field",
            "@id": f"{name}/{f.name}",
            "name": f.name,
            "description": COLUMNS.get(f.name, f.name),
            "dataType": _data_type(f.type),
            "source": {"fileObject": {"@id": file_id}, "extract": {"column": f.name}},
        }
        for f in schema
        if not pa.types.is_nested(f.type) and not pa.types.is_binary(f.type)
    ]
    return {
        "@type": "cr:RecordSet",
        "@id": name,
        "name": name,
        "description": f"The pairs of the {name} set, one record per pair.",
        "field": fields,
    }


def _image_records() -> dict[str, Any]:
    """One record per image file: its path in the export and its content."""

    def field(name: str, what: str, data_type: str, prop: str) -> dict[str, Any]:
        return {
            "@type": "cr:Field",
            "@id": f"images/{name}",
            "name": name,
            "description": what,
            "dataType": data_type,
            "source": {"fileSet": {"@id": "image-files"}, "extract": {"fileProperty": prop}},
        }

    return {
        "@type": "cr:RecordSet",
        "@id": "images",
        "name": "images",
        "description": "The image files; a pair's file_a and file_b are an image's path.",
        "field": [
            field("path", "The file's path in the export.", "sc:Text", "fullpath"),
            field("image", "The photo.", "sc:ImageObject", "content"),
        ],
    }


def _shard_records() -> dict[str, Any]:
    """One record per pair of the shards: its id and both photos (their ``bytes``)."""

    def field(name: str, what: str, data_type: str, bytes_of: bool) -> dict[str, Any]:
        source: dict[str, Any] = {"fileSet": {"@id": "shards"}, "extract": {"column": name}}
        if bytes_of:
            source["transform"] = {"jsonPath": "bytes"}
        return {
            "@type": "cr:Field",
            "@id": f"photos/{name}",
            "name": name,
            "description": what,
            "dataType": data_type,
            "source": source,
        }

    return {
        "@type": "cr:RecordSet",
        "@id": "photos",
        "name": "photos",
        "description": "The pairs of the shards with both photos; pair_id joins the sets.",
        "field": [
            field("pair_id", "The pair's id, as in the sets.", "sc:Text", False),
            field("img_a", "The first photo.", "sc:ImageObject", True),
            field("img_b", "The second photo.", "sc:ImageObject", True),
        ],
    }


def describe(
    folder: Path,
    sets: Mapping[str, str],
    *,
    name: str,
    description: str,
    licenses: Iterable[str],
    creators: Iterable[str],
    version: str,
    extra_files: Iterable[str] = (),
    images: str | None = None,
    shards: str | None = None,
) -> dict[str, Any]:
    """The metadata of ``folder``: ``sets`` maps each set to its parquet file (relative);
    ``images``, a folder of the image files, adds them as a FileSet and a record set
    ``images`` (``images/path``, ``images/image``), whose paths are the sets' ``file_a`` and
    ``file_b``; ``shards``, a glob of parquet shards with the photos embedded (hf), adds them
    and a record set ``photos`` (``photos/pair_id``, ``photos/img_a``, ``photos/img_b``)."""
    distribution, record_sets = [], []
    for rel in [*sets.values(), *extra_files]:
        fmt = "application/x-parquet" if rel.endswith(".parquet") else "text/csv"
        distribution.append(
            {
                "@type": "cr:FileObject",
                "@id": rel,
                "name": rel,
                "contentUrl": rel,
                "encodingFormat": fmt,
                "sha256": sha256_file(folder / rel),
            }
        )
    for set_name, rel in sets.items():
        record_sets.append(_record_set(set_name, rel, pq.read_schema(folder / rel)))
    if images is not None:
        distribution.append(
            {
                "@type": "cr:FileSet",
                "@id": "image-files",
                "name": "image-files",
                "description": "The photos (and mirrors) the pairs name.",
                "encodingFormat": "image/jpeg",
                "includes": f"{images}/**/*",
            }
        )
        record_sets.append(_image_records())
    if shards is not None:
        distribution.append(
            {
                "@type": "cr:FileSet",
                "@id": "shards",
                "name": "shards",
                "description": "Every pair with both photos embedded.",
                "encodingFormat": "application/x-parquet",
                "includes": shards,
            }
        )
        record_sets.append(_shard_records())
    return {
        "@context": CONTEXT,
        "@type": "sc:Dataset",
        "conformsTo": CONFORMS_TO,
        "name": name,
        "description": description,
        "version": version,
        "datePublished": datetime.date.today().isoformat(),
        "license": sorted(set(licenses)) or ["unknown"],
        "citeAs": CITATION,
        "url": "https://doppelgangers-3d.github.io/",
        "creator": [{"@type": "sc:Person", "name": c} for c in creators],
        "distribution": distribution,
        "recordSet": record_sets,
    }


def write_for_manifest(
    folder: Path, sets: Iterable[str], card: dict[str, Any], version: str, into: Path | None = None
) -> Path:
    """croissant.json of a manifest folder whose sets were rewritten (remove, hydrate): the
    name, creators and licenses its card gives; ``into``: where the new sets are staged
    (and croissant.json goes), when not in ``folder`` itself."""
    publish = card.get("publish", {})
    metadata = describe(
        into or folder,
        {s: f"{s}.parquet" for s in sets},
        name=publish.get("name") or folder.resolve().name,
        description=publish.get("description") or DESCRIPTION,
        licenses=card.get("licenses", {}).get("images_by_license", {}),
        creators=publish.get("creators", []),
        version=version,
    )
    return write(into or folder, metadata)


def write(folder: Path, metadata: dict[str, Any]) -> Path:
    return write_json(folder / FILE, metadata)
