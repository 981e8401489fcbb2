"""Stage 2: mine pairs with COLMAP and filter mislabels (see :mod:`.stage`, :mod:`.knn`)."""
