"""doppel-data: rebuild the Doppelgangers pair dataset from Wikimedia Commons and MegaDepth."""

from doppel_data.version import __version__

__all__ = ["__version__", "read_manifest"]


def __getattr__(name: str) -> object:  # lazy: `import doppel_data` stays cheap
    if name == "read_manifest":
        from doppel_data.publish.manifest import read_manifest

        return read_manifest
    raise AttributeError(name)
