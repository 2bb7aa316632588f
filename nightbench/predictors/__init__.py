"""Predictions: read them from disk (files.py) or produce them by running a predictor over a split (run.py)."""

from nightbench.predictors.files import PredictionSet, load_entry, open_predictions
from nightbench.predictors.predict import load_predictor, predict_split

__all__ = ["PredictionSet", "load_entry", "open_predictions", "load_predictor", "predict_split"]
