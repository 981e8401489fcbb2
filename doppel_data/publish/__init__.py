"""What a manifest folder promises its readers: the sets and their reader (:mod:`.manifest`),
license families and the rule split applies (:mod:`.licenses`), Croissant metadata
(:mod:`.croissant`) and the matchers' names (:mod:`.matcher_names`)."""
