"""Talking to a MediaWiki (Wikimedia Commons or the test wiki): a library of crawl and discover.

- :mod:`.names`: Commons' API address, category titles, scene slugs (light);
- :mod:`.api`: the Action API over ``mwclient.Site``, with our continuation and politeness;
- :mod:`.walk`: the category tree, redirects followed, direction labels inherited.
"""
