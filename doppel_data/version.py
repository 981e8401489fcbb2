"""The package's version, in a module of its own: the done markers and the User-Agent name
it without importing the package's root (whose ``read_manifest`` imports them in turn)."""

__version__ = "0.1.0"
