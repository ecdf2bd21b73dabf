"""Pose refinement and verification against the bin model (open3d).

- :mod:`binpose.refine.icp`: point-to-plane ICP of the bin model against the scan;
- :mod:`binpose.refine.verify`: a pose rendered into the scan's pixel grid and compared
  per pixel (surface matched, seen through, occluded, missing);
- :mod:`binpose.refine.select`: hypotheses (the network's pose, its twin, 90-degree turns)
  refined by ICP, the best-verified one kept;
- :mod:`binpose.refine.confidence`: the calibrated confidence and the verified flag.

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
from binpose.refine.confidence import (
    Calibration,
    CalibrationError,
    calibration_for,
    fit_calibration,
    load_calibration,
)
from binpose.refine.icp import (
    FitScore,
    IcpConfig,
    IcpProblem,
    crop_points_to_bin,
    fit_score,
)
from binpose.refine.select import Candidate, RefineConfig, Selection, refine_and_select, verify_pose
from binpose.refine.verify import PoseVerifier, Verification, VerifyConfig

__all__ = [
    "DEFAULT_BOX_BOUNDS_MM",
    "WALL_MM",
    "BinModel",
    "Calibration",
    "CalibrationError",
    "Candidate",
    "FitScore",
    "IcpConfig",
    "IcpProblem",
    "PoseVerifier",
    "RefineConfig",
    "Selection",
    "Verification",
    "VerifyConfig",
    "box_bin_model",
    "calibration_for",
    "crop_points_to_bin",
    "fit_calibration",
    "fit_score",
    "load_bin_model",
    "load_bin_model_cached",
    "load_calibration",
    "refine_and_select",
    "sample_bin_model",
    "verify_pose",
]
