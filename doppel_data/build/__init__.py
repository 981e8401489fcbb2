"""Stage 6: the whole dataset from one command (see :mod:`.stage`)."""
