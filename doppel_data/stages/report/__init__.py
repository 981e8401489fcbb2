"""Stage 5: the dataset report (see :mod:`.runner`)."""
