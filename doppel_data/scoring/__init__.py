"""Scoring pair classifiers: AP and ROC AUC with bootstrap intervals (:mod:`.metrics`),
predictions read and checked (:mod:`.predictions`), a model scored on a set beside the
baselines and the paper (:mod:`.evaluation`), and its tables and curves (:mod:`.tables`)."""
