"""The training options' vocabularies, importable without torch (``binpose --help``)."""

from __future__ import annotations

from binpose.symmetry import SYMMETRY_LOSSES

__all__ = ["SCHEDULES", "SELECT_BY", "SYMMETRY_LOSSES"]

SCHEDULES = ("constant", "cosine")
"""Learning-rate schedules of :class:`binpose.training.loop.FitSettings`."""
SELECT_BY = ("error", "loss")
"""What picks the best epoch (``best.pt``): the lowest validation mean rotation error
(binpose) or the lowest validation loss, the training loss on the validation set (the
rotation paper's code)."""
