"""The stages, one package each, found by their command's name (``mine-pairs``:
``mine_pairs/``). A stage imports libraries and its own package, never another stage; the
registry (:mod:`doppel_data.registry`) names them by import path."""
