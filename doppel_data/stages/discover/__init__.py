"""Stage: `doppel-data discover` (see :mod:`.runner`)."""
