"""Stage: `doppel-data validate` (see :mod:`.runner`)."""
