"""Stage 1: crawl a Wikimedia Commons category tree (see :mod:`.stage`)."""

from doppel_data.crawl.stage import CrawlConfig, run

__all__ = ["CrawlConfig", "run"]
