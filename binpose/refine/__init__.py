"""Pose refinement: point-to-plane ICP of the bin model against the scan (open3d).

Importing this package is cheap; open3d loads on the first refinement.
"""

from __future__ import annotations

from binpose.refine.bin_model import (
    DEFAULT_BOX_BOUNDS_MM,
    WALL_MM,
    BinModel,
    box_bin_model,
    load_bin_model,
    load_bin_model_cached,
    sample_bin_model,
)
from binpose.refine.icp import (
    FitScore,
    IcpConfig,
    RefineResult,
    accept_refinement,
    crop_points_to_bin,
    fit_score,
    refine_pose_icp,
)

__all__ = [
    "DEFAULT_BOX_BOUNDS_MM",
    "WALL_MM",
    "BinModel",
    "FitScore",
    "IcpConfig",
    "RefineResult",
    "accept_refinement",
    "box_bin_model",
    "crop_points_to_bin",
    "fit_score",
    "load_bin_model",
    "load_bin_model_cached",
    "refine_pose_icp",
    "sample_bin_model",
]
