"""doppel-data: rebuild the Doppelgangers pair dataset from Wikimedia Commons and MegaDepth."""

__version__ = "0.1.0"
