"""The model's hyperparameter choices, importable without scipy (the command line's options)."""

from __future__ import annotations

ASSOCIATIONS = ("manual", "full")
SOLVERS = ("newton", "bfgs", "lbfgs")
