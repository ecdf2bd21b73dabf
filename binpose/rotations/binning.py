"""Angles as classes: the 1-degree bins of the paper's ``Euler bin`` and ``A-A bin`` heads.

Two kinds of bins (degrees; class ``k`` covers ``[start + k, start + k + 1)``):

- :data:`EULER_BINS`: 360 bins over [-180, 180) for each of the three Euler angles; class
  ``k`` is centred on ``-179.5 + k``. The angles wrap around (179.9 and -179.9 are 0.2
  apart), so class indices are taken modulo 360 and the soft decoding is the **circular
  mean** ``atan2(sum p_k sin c_k, sum p_k cos c_k)`` of the bin centres ``c_k`` weighted by
  the softmax ``p`` (a plain weighted average would put a prediction split between
  179.5 and -179.5 at 0, the opposite side).
- :data:`AA_BINS`: 180 bins over [0, 180] for the axis-angle angle (which lives in
  [0, pi]; its sign is carried by the axis); class ``k`` is centred on ``k + 0.5`` and
  180 deg itself falls in the last class. The soft decoding is the plain weighted average
  of the centres, which stays inside (0, pi).

Two other decodings, the rotation paper's public code (github kiwaikiki/3Drot,
``siet/my_infer.py`` and ``siet/my_loss.py``), for ``--bin-decode argmax``:

- :meth:`AngleBins.argmax_angle`: the centre of the most likely class, its test-time
  decoding (it takes the class's lower edge, ``k`` degrees: at most half a bin, 0.5 deg,
  from the centre used here);
- :meth:`AngleBins.linear_angle`: its training-time soft decoding of Euler bins (config
  3): the plain softmax-weighted mean of the bin centres over [0, 360) degrees, which fails
  across the 0/360 seam (a prediction split between 359.5 and 0.5 decodes near 180).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from binpose.rotations._numerics import safe_atan2

__all__ = ["AA_BINS", "EULER_BINS", "AngleBins"]


@dataclass(frozen=True)
class AngleBins:
    """``n`` bins of 1 degree from ``start_deg``; ``circular``: angles wrap modulo 360."""

    n: int
    start_deg: float
    circular: bool

    def centres(self, like: torch.Tensor) -> torch.Tensor:
        """(n,) bin centres in radians, dtype/device of ``like``."""
        k = torch.arange(self.n, dtype=like.dtype, device=like.device)
        return torch.deg2rad(self.start_deg + k + 0.5)

    def classes(self, angle: torch.Tensor) -> torch.Tensor:
        """Class indices (...) int64 of angles (...) in radians.

        Circular bins take the index modulo ``n`` (an angle of exactly 180 deg is class 0,
        the bin [-180, -179)); linear bins clamp into [0, n - 1].
        """
        k = torch.floor(torch.rad2deg(angle) - self.start_deg).long()
        return torch.remainder(k, self.n) if self.circular else k.clamp(0, self.n - 1)

    def one_hot(self, angle: torch.Tensor) -> torch.Tensor:
        """(..., n) one-hot class distributions of angles (...) in radians."""
        idx = self.classes(angle)
        out = torch.zeros(*angle.shape, self.n, dtype=angle.dtype, device=angle.device)
        return out.scatter_(-1, idx[..., None], 1.0)

    def soft_angle(self, logits: torch.Tensor) -> torch.Tensor:
        """Angles (...) in radians decoded from (..., n) logits (softmax, differentiable).

        Circular bins: the circular mean of the centres (an undefined mean, e.g. uniform
        probabilities, gives 0 with zero gradient); linear bins: the weighted average.
        """
        if logits.shape[-1] != self.n:
            raise ValueError(f"expected (..., {self.n}) logits, got {tuple(logits.shape)}")
        p = torch.softmax(logits, dim=-1)
        c = self.centres(logits)
        if not self.circular:
            return p @ c
        sc = p @ torch.stack((c.sin(), c.cos()), dim=-1)  # one matrix product: (..., 2)
        return safe_atan2(sc[..., 0], sc[..., 1])

    def argmax_angle(self, logits: torch.Tensor) -> torch.Tensor:
        """Angles (...) in radians: the centre of each (..., n) logit vector's most likely
        class (not differentiable; ties go to the lowest class)."""
        if logits.shape[-1] != self.n:
            raise ValueError(f"expected (..., {self.n}) logits, got {tuple(logits.shape)}")
        return self.centres(logits)[torch.argmax(logits, dim=-1)]

    def linear_angle(self, logits: torch.Tensor) -> torch.Tensor:
        """Angles (...) in radians: the softmax-weighted plain mean of the bin centres, with
        circular bins' centres taken in [0, 2 pi) as the reference does (differentiable).

        For linear bins this is :meth:`soft_angle`. For circular bins it is the reference's
        config-3 decoding, kept for ``--bin-decode argmax``: it has a seam at 0 = 360
        degrees, where a distribution split between the two ends averages to the far side.
        """
        if logits.shape[-1] != self.n:
            raise ValueError(f"expected (..., {self.n}) logits, got {tuple(logits.shape)}")
        c = self.centres(logits)
        if self.circular:
            c = torch.remainder(c, 2 * torch.pi)
        return torch.softmax(logits, dim=-1) @ c


EULER_BINS = AngleBins(n=360, start_deg=-180.0, circular=True)
"""Each Euler angle: 360 classes of 1 deg over [-180, 180), wrapping."""

AA_BINS = AngleBins(n=180, start_deg=0.0, circular=False)
"""The axis-angle angle: 180 classes of 1 deg over [0, 180]."""
