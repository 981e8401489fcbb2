"""Stage 3a: mirrored negatives (see :mod:`.stage`)."""
