"""Stage: `doppel-data validate` (see :mod:`.stage`)."""
