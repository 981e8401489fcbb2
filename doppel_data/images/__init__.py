"""Image files: decoding what the sources accept (:mod:`.decode`) and drawing thumbnails and
matched pairs (:mod:`.drawing`) for the report's sheets and the review page."""
