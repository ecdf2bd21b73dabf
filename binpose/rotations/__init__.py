"""Rotation representations, their losses and the paper's (representation, loss) configs.

Public API (see docs/contracts.md)::

    from binpose.rotations import get_representation, REPRESENTATIONS, CONFIGS, get_config
    rep = get_representation("gs6d")     # .name .label .dim .decode .encode .confidence
    cfg = get_config(18)                 # .id .name .representation .loss_label .loss
    get_config(3).with_bin_decode("argmax")   # a binned head decoding as the reference does

Conventions: rotation matrices (..., 3, 3) act on column vectors; quaternions are
(x, y, z, w); angles in radians. The tensor code is in :mod:`.conversions` (``<src>_to_<dst>``
functions), :mod:`.losses` and :mod:`.binning`; importing this package does not import
torch.
"""

from binpose.rotations.configs import (
    BEST_FIVE,
    BEYOND,
    CONFIGS,
    PAPER,
    SYMMETRIC,
    RotationConfig,
    get_config,
)
from binpose.rotations.representations import (
    BIN_DECODES,
    REPRESENTATIONS,
    Representation,
    get_representation,
)

__all__ = [
    "BEST_FIVE",
    "BEYOND",
    "BIN_DECODES",
    "CONFIGS",
    "PAPER",
    "REPRESENTATIONS",
    "SYMMETRIC",
    "Representation",
    "RotationConfig",
    "get_config",
    "get_representation",
]
