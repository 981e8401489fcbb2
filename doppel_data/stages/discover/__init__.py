"""Stage: `doppel-data discover` (see :mod:`.stage`)."""
