"""Stage 2d: pairs labelled by where the cameras stood (see :mod:`.runner`)."""
