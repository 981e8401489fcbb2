"""Stage 3a: mirrored negatives (see :mod:`.runner`)."""
