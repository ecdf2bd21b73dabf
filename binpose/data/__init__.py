"""From a Scan to the network's input and labels: THE one preprocessing path.

- :class:`InputSpec`: size, channels, normalisation and resize rule (inside checkpoints);
  :class:`ResizeRule`: the resize settings, one object, held by the spec.
- :func:`resize_points`: validity-aware resize (valid-only area mean, depth-spread guard).
- :func:`prepare_input`: ``Scan -> (C, H, W) float32``, used by training, the Predictor,
  the service and the viewer alike; :func:`scan_to_points` + :func:`points_to_input` are
  its two halves (the dataset augments in between).
- :func:`compute_normalisation`, :func:`make_label`, :class:`AugmentConfig`,
  :func:`augment_sample`.
- :class:`BinScanDataset`, :class:`ResizedScans`, :func:`compute_spec` (these import torch,
  loaded on first use so that ``import binpose.data`` stays light).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from binpose._lazy import lazy_exports
from binpose.data.augment import (
    AugmentConfig,
    AugmentedSample,
    apply_rigid_motion,
    augment_sample,
    sample_rigid_motion,
)
from binpose.data.labels import canonical_label, make_label
from binpose.data.normalise import compute_normalisation, normalise_channels, points_to_channels
from binpose.data.prepare import points_to_input, prepare_input, resize_scan, scan_to_points
from binpose.data.resize import ResizedPoints, ResizeRule, resize_points
from binpose.data.spec import InputSpec

if TYPE_CHECKING:  # pragma: no cover
    from binpose.data.dataset import BinScanDataset, ResizedScans, compute_spec, load_item

__all__ = [
    "AugmentConfig",
    "AugmentedSample",
    "BinScanDataset",
    "InputSpec",
    "ResizeRule",
    "ResizedPoints",
    "ResizedScans",
    "apply_rigid_motion",
    "augment_sample",
    "canonical_label",
    "compute_normalisation",
    "compute_spec",
    "load_item",
    "make_label",
    "normalise_channels",
    "points_to_channels",
    "points_to_input",
    "prepare_input",
    "resize_points",
    "resize_scan",
    "sample_rigid_motion",
    "scan_to_points",
]


__getattr__, __dir__ = lazy_exports(
    __name__,
    {name: ".dataset" for name in ("BinScanDataset", "ResizedScans", "compute_spec", "load_item")},
)
