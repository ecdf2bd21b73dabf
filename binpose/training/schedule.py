"""The learning-rate schedule of a bin run (``binpose train --schedule``), torch-free.

``constant`` (the paper: ``lr`` throughout) or ``cosine``: a linear warm-up over
``warmup_epochs``, then a cosine decay to ``lr * min_lr_ratio`` at the last step. The rate is
a pure function of the step index and the run's settings, so a resumed run with the same
settings follows the same schedule.
"""

from __future__ import annotations

import math

from binpose.training.choices import SCHEDULES

__all__ = ["learning_rate"]


def learning_rate(
    step: int,
    steps_per_epoch: int,
    *,
    lr: float,
    schedule: str,
    epochs: int,
    warmup_epochs: float = 1.0,
    min_lr_ratio: float = 0.0,
) -> float:
    """The learning rate of optimisation step ``step`` (0-based, over the whole run).

    Args:
        step: global step index, ``(epoch - 1) * steps_per_epoch + step_in_epoch``.
        steps_per_epoch: optimiser steps in one epoch (>= 1).
        lr: the base (peak) learning rate.
        schedule: one of :data:`~binpose.training.choices.SCHEDULES`.
        epochs: the run's length in epochs.
        warmup_epochs: length of the linear warm-up (``cosine`` only), in epochs.
        min_lr_ratio: the final rate as a share of ``lr`` (``cosine`` only).

    >>> learning_rate(0, 10, lr=1e-3, schedule="constant", epochs=5)
    0.001
    >>> learning_rate(4, 10, lr=1e-3, schedule="cosine", epochs=5)  # half-way up the warm-up
    0.0005
    """
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
    if schedule == "constant":
        return lr
    total = max(1, epochs * steps_per_epoch)
    warm = warmup_epochs * steps_per_epoch
    if warm > 0 and step < warm:
        return lr * min(1.0, (step + 1) / warm)
    span = max(1.0, total - warm)
    progress = min(1.0, max(0.0, (step - warm) / span))
    floor = lr * min_lr_ratio
    return floor + (lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))
