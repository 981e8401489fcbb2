"""The COLMAP library every matching stage uses (mine-pairs, flip, megadepth, report).

- :mod:`.options`: the settings (:class:`ColmapConfig`), their fingerprint, pycolmap options;
- :mod:`.database`: the one reader (and the settings stamp) of COLMAP's SQLite database;
- :mod:`.features`: extract and match what the database does not hold yet;
- :mod:`.mirror`: mirrored copies of images and their pairs (flip and megadepth).

It imports no stage.
"""
