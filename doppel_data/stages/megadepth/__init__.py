"""Stage 3b: MegaDepth pairs (see :mod:`.runner`)."""
