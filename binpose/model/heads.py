"""Output heads: a linear layer (the rotation paper) or a small MLP (the bin paper)."""

from __future__ import annotations

from torch import nn

__all__ = ["MLP_HIDDEN", "make_head"]

MLP_HIDDEN = 256
"""Hidden width of the MLP head."""


def make_head(in_features: int, out_features: int, head: str = "linear") -> nn.Module:
    """One head mapping pooled features to raw outputs.

    Args:
        in_features: trunk feature width F.
        out_features: output size D (a representation's ``dim``, or 3 for translation).
        head: ``"linear"`` (Linear(F, D)) or ``"mlp"`` (Linear(F, 256)-ReLU-Linear(256, D)).

    Returns:
        A module mapping (N, F) -> (N, D).
    """
    if out_features < 1:
        raise ValueError(f"a head needs out_features >= 1, got {out_features}")
    if head == "linear":
        return nn.Linear(in_features, out_features)
    if head == "mlp":
        return nn.Sequential(
            nn.Linear(in_features, MLP_HIDDEN),
            nn.ReLU(inplace=True),
            nn.Linear(MLP_HIDDEN, out_features),
        )
    raise ValueError(f"head must be 'linear' or 'mlp', got {head!r}")
