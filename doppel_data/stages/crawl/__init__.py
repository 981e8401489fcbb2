"""Stage 1: crawl a Wikimedia Commons category tree (see :mod:`.runner`)."""
