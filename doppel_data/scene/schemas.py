"""Column contracts of the files stages hand each other: later stages read these."""

from __future__ import annotations

import pyarrow as pa

IMAGES = pa.schema(
    [
        ("scene", pa.string()),
        ("image_id", pa.string()),  # "commons:<pageid>"
        ("page_id", pa.int64()),
        ("title", pa.string()),
        ("sha1", pa.string()),
        ("mime", pa.string()),
        ("width", pa.int64()),
        ("height", pa.int64()),
        ("size_bytes", pa.int64()),
        ("url", pa.string()),
        ("thumb_url", pa.string()),
        ("description_url", pa.string()),
        ("local_path", pa.string()),  # relative to the scene folder
        ("local_width", pa.int64()),
        ("local_height", pa.int64()),
        ("categories", pa.list_(pa.string())),
        ("direction", pa.string()),
        ("direction_rule", pa.string()),
        ("license", pa.string()),
        ("license_url", pa.string()),
        ("artist", pa.string()),
        ("status", pa.string()),  # ok | skipped | failed
        ("reason", pa.string()),
        # where the camera stood and looked (docs/labels.md), and the side that gives
        ("camera_lat", pa.float64()),
        ("camera_lon", pa.float64()),
        ("camera_heading", pa.float64()),  # degrees from north, clockwise
        ("geo_source", pa.string()),  # exif | location-template | geodata
        ("geo_direction", pa.string()),
        ("geo_reason", pa.string()),  # why geometry gave no side: no position, too far, ...
        ("label_source", pa.string()),  # category | geometry | both | conflict | review
        # when the version we have was uploaded (Commons' imageinfo timestamp): a release
        # names the version, so that hydrate fetches this one (docs/publish.md)
        ("timestamp", pa.string()),
        # a posed collection's cameras (import-folder --poses; docs/geo-pairs.md)
        ("camera_fov", pa.float64()),  # horizontal field of view, degrees
        ("camera_altitude", pa.float64()),  # metres
        ("captured_at", pa.float64()),  # seconds since 1970, UTC
        ("sequence", pa.string()),  # a Mapillary sequence (frames of one capture run)
        # the file at local_path as its writer wrote it: its size and its dHash
        # (doppel_data.images.hashes.dhash_hex, 16 hex digits). split's leakage check reads
        # the hash rather than decode every photo again while the file has that size; both
        # are null in scenes made before they were written (split then hashes the file)
        ("local_bytes", pa.int64()),
        ("dhash", pa.string()),
    ]
)

# what every reader of images.parquet relies on (a MegaDepth or mirror table has these too)
IMAGES_READ = pa.schema(
    [IMAGES.field(n) for n in ("image_id", "local_path", "sha1", "direction", "status")]
)

CATEGORIES = pa.schema(
    [
        ("scene", pa.string()),
        ("page_id", pa.int64()),
        ("title", pa.string()),
        ("depth", pa.int64()),
        ("parent_id", pa.int64()),
        ("redirect_from", pa.string()),
        ("own_label", pa.string()),
        ("own_rule", pa.string()),
        ("label", pa.string()),
        ("rule", pa.string()),
        ("n_files", pa.int64()),
    ]
)

# SCENE_DIR/pairs.parquet, written by mine-pairs: one row per pair with a raw match. The
# ``suspicious`` column is not stored: Scene.read_pairs joins it from suspicious.parquet, the
# mislabel filter's own file (every file has one writer).
PAIRS = pa.schema(
    [
        ("scene", pa.string()),
        ("image_a", pa.string()),
        ("image_b", pa.string()),
        ("n_kp_a", pa.int64()),
        ("n_kp_b", pa.int64()),
        ("n_raw_matches", pa.int64()),
        ("n_inliers", pa.int64()),
        ("config", pa.string()),
        ("verified", pa.bool_()),
        ("direction_a", pa.string()),
        ("direction_b", pa.string()),
        ("label", pa.int8()),
    ]
)
SUSPICIOUS_COLUMN = pa.field("suspicious", pa.bool_())
# where a verified pair's inliers fall (doppel_data.colmap.evidence), the last columns of the
# pairs.parquet that mine-pairs writes: NaN where there was no homography; files without them
# (adopted, older) are read and judged by the counts alone
PAIR_EVIDENCE = pa.schema(
    [
        ("coverage", pa.float64()),  # overlap cells with keypoints that hold an inlier
        ("conflict", pa.float64()),  # textured overlap keypoints with no inlier near
        ("overlap", pa.float64()),  # keypoints inside the other image's view
    ]
)
PAIRS_MINED = pa.schema([*PAIRS, *PAIR_EVIDENCE])

# SCENE_DIR/geo_pairs.parquet, written by geo-pairs: the geometry behind each pair's label
GEO_PAIRS = pa.schema(
    [
        ("scene", pa.string()),
        ("image_a", pa.string()),
        ("image_b", pa.string()),
        ("path_a", pa.string()),
        ("path_b", pa.string()),
        ("label", pa.int8()),
        ("distance", pa.float64()),  # metres between the cameras
        ("turn", pa.float64()),  # degrees between the headings
        ("overlap", pa.float64()),  # the view cones' shared area over the smaller one's
    ]
)

# SCENE_DIR/flip/pairs.parquet and MegaDepth pairs: pairs.parquet plus where they came from.
FLIP_PAIRS = PAIRS.append(pa.field("source", pa.string())).append(pa.field("flipped", pa.string()))
MEGADEPTH_PAIRS = FLIP_PAIRS.append(pa.field("overlap", pa.float64()))

# MANIFEST_DIR/{train,train_flip,train_megadepth,test}.parquet, written by split.
MANIFEST = pa.schema(
    [
        ("pair_id", pa.string()),
        ("split", pa.string()),  # train | test
        ("set", pa.string()),  # train | train_flip | train_megadepth | test
        ("scene", pa.string()),
        ("image_a", pa.string()),
        ("image_b", pa.string()),
        ("path_a", pa.string()),  # relative to MANIFEST_DIR/data
        ("path_b", pa.string()),
        ("sha1_a", pa.string()),
        ("sha1_b", pa.string()),
        ("label", pa.int8()),
        ("n_raw_matches", pa.int64()),
        ("n_inliers", pa.int64()),
        ("n_kp_a", pa.int64()),
        ("n_kp_b", pa.int64()),
        ("source", pa.string()),  # natural | flip | megadepth
        ("flipped", pa.string()),  # a | b | null
    ]
)

# SCENE_DIR/suspicious.parquet, written by the mislabel filter (mine-pairs, filter).
SUSPICIOUS = pa.schema(
    [
        ("image_id", pa.string()),
        ("direction", pa.string()),
        ("neighbour_directions", pa.list_(pa.string())),
        ("neighbours", pa.list_(pa.string())),
        ("agreement", pa.float64()),
        ("flagged", pa.bool_()),
        # out-voted, but its category and geometry agree: not flagged (docs/labels.md)
        ("kept_by_geometry", pa.bool_()),
    ]
)
# the margin rule's evidence (docs/mine.md), and the rule whose verdict ``flagged`` is: files
# written before these columns existed are still read (``optional``)
SUSPICIOUS_EVIDENCE = pa.schema(
    [
        ("own_matches", pa.float64()),  # mean verified matches with its own side's photos
        ("other_direction", pa.string()),  # the other side it matches best
        ("other_matches", pa.float64()),  # mean verified matches with that side's photos
        ("margin", pa.float64()),  # log((other + 1) / (own + 1))
        ("score", pa.float64()),  # the margin in robust deviations above its side's median
        ("rule", pa.string()),  # evidence | margin | paper
        # the evidence rule: the probability that the photo is misfiled (NaN: not judged)
        ("doubt", pa.float64()),
    ]
)
SUSPICIOUS_WRITTEN = pa.schema([*SUSPICIOUS, *SUSPICIOUS_EVIDENCE])

STATUSES = ("ok", "skipped", "failed")
