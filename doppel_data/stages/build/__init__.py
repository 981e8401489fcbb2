"""Stage 6, `doppel-data build`: the whole dataset from one command (see :mod:`.runner`)."""
