"""The training options' vocabularies, importable without torch (``binpose --help``)."""

from __future__ import annotations

__all__ = ["SCHEDULES", "SYMMETRY_LOSSES"]

SCHEDULES = ("constant", "cosine")
"""Learning-rate schedules of :class:`binpose.training.loop.FitSettings`."""
SYMMETRY_LOSSES = ("canonical", "min")
"""How the rotation loss treats the object's symmetry (see ``FitSettings``)."""
