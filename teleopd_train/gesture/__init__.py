"""Training and scoring of the gesture MCCNN (paper 2): window coverage, SGD training, stream scores."""

from .scoring import Segment, StreamScore, edit_distance, event_outcomes, levenshtein_accuracy, score_stream
from .training import Jitter, confusion, coverage, f_scores, train

__all__ = [
    "Jitter", "Segment", "StreamScore", "confusion", "coverage", "edit_distance", "event_outcomes", "f_scores",
    "levenshtein_accuracy", "score_stream", "train",
]
