"""Training and scoring of the hand CNN (paper 1): synthetic crops, datasets, training, calibration, scores."""

from .calibration import ece, fit_temperature, foreground_range, reliability
from .dataset import load
from .scoring import SequenceScore, score_sequence
from .synthetic import generate
from .train import TrainBudget, accuracy, predict, subject_split, train_model

__all__ = [
    "SequenceScore", "TrainBudget", "accuracy", "ece", "fit_temperature", "foreground_range", "generate", "load",
    "predict", "reliability", "score_sequence", "subject_split", "train_model",
]
