"""Stage 2: mine pairs with COLMAP and filter mislabels (see :mod:`.runner`, :mod:`.knn`)."""
