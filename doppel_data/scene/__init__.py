"""The scene folder and its files: what every stage reads and writes, and how.

- :mod:`.folder`: :class:`~.folder.Scene`, every path of a scene folder and its readers;
- :mod:`.schemas`: the file contracts (columns and types of each parquet file);
- :mod:`.files`: atomic writes (parquet, JSON, bytes) and checked reads;
- :mod:`.markers`, :mod:`.locks`: done markers and one writer per folder;
- :mod:`.paths`: scene names, manifest paths and URLs from users, checked once;
- :mod:`.checksums`: ``SHA256SUMS`` of a published folder.

A library: it imports no stage.
"""
