"""Stage ``review``: a local page to confirm or fix flagged images and doubtful pairs."""
