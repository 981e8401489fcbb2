"""Stage 4: train and test manifests (see :mod:`.runner`)."""
