"""Stage: `doppel-data export` (see :mod:`.runner`)."""
