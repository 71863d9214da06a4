"""Fitting the hand model to 3-D characteristic points (no bpy, no OpenCV).

`fit_take` is the entry point; `fast` (default) and `leekunii` (the paper's algorithm) are the methods.
"""

from .common import METHODS, FitResult, er, fit_take, goal_weights, status_of

__all__ = ["METHODS", "FitResult", "er", "fit_take", "goal_weights", "status_of"]
