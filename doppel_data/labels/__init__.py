"""What an image's side is, and why: a library of the sources, mine-pairs, split and review.

- :mod:`.directions`: the direction words of category names;
- :mod:`.geo`, :mod:`.exif`, :mod:`.location`: where the camera stood (EXIF GPS, Commons'
  ``{{Location}}`` templates) and the bearing sectors that label it;
- :mod:`.landmarks`: the landmark lists (the package's and a user's);
- :mod:`.decisions`: a person's decisions (``review.parquet``) and how every stage applies them.
"""
