"""The MegaScenes bucket: where its files are, how to reach them, how to read them."""
