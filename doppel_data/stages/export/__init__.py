"""Stage: `doppel-data export` (see :mod:`.stage`)."""
