"""``doppel-data matches``: per-pair match files in the layout the official training code reads."""
