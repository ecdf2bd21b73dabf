"""Calibrated confidence of a final pose, and the verified flag.

The confidence is the probability that a pose is *correct* (rotation error < 5 degrees,
symmetry-aware, and translation error < 10 mm), predicted from the pose's verification
features (:data:`binpose.refine.verify.FEATURE_NAMES`: inlier, violation, occluded and
missing shares, inlier RMSE, log of the model's pixel count, turn and slide margins,
contents and unseeable shares) by a logistic
regression on standardised features:

    confidence = 1 / (1 + exp(-(b + sum_i w_i (f_i - mean_i) / scale_i)))

It is fitted by ``binpose calibrate`` on annotated scans the model was not trained on
(scikit-learn's ``LogisticRegression``; the fitted numbers are stored as JSON, and applying
them needs numpy only). A pose is **verified** when its confidence reaches the stored
threshold, chosen on the calibration scans as the lowest at which the poses kept are
correct at the asked precision (99.5 % by default), and the scan pins it down (no free
direction, :attr:`binpose.refine.verify.Verification.ambiguous`); the calibration file
records the precision and coverage measured there.

Where a calibration is looked up (:func:`calibration_for`): ``<checkpoint stem>.calibration.json``
beside the checkpoint, else the one shipped with binpose (``binpose/models/
pretrained.calibration.json``, fitted for the pretrained model on the simulator's held-out setting;
the features describe the pose against the scan, not the network, so it is a reasonable
default for other models too, and ``binpose calibrate`` fits one for yours).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from binpose._deps import require
from binpose.errors import BinposeError
from binpose.io_utils import atomic_write_text
from binpose.refine.verify import FEATURE_NAMES, Verification

__all__ = [
    "CORRECT_ROT_DEG",
    "CORRECT_T_MM",
    "DEFAULT_CALIBRATION_PATH",
    "Calibration",
    "CalibrationError",
    "calibration_for",
    "calibration_path_for",
    "choose_threshold",
    "fit_calibration",
    "load_calibration",
]

CORRECT_ROT_DEG = 5.0
"""A pose is correct for the calibration when its rotation error is below this (degrees)."""

CORRECT_T_MM = 10.0
"""... and its translation error below this (mm)."""

DEFAULT_CALIBRATION_PATH = (
    Path(__file__).resolve().parent.parent / "models" / "pretrained.calibration.json"
)
"""The calibration shipped with binpose (fitted for the pretrained model)."""

FORMAT = "binpose-calibration/2"
"""/2: the verification features of the pinned-down test (slide margin, contents and
unseeable shares; missing measurements as evidence). A /1 file's weights mean other things."""


class CalibrationError(BinposeError):
    """A calibration file that is missing, unreadable or not a binpose calibration."""


@dataclass(frozen=True)
class Calibration:
    """A fitted confidence model (see the module docstring).

    Attributes:
        features: the names of the features it uses, in order: distinct names of
            :data:`FEATURE_NAMES` (a calibration fitted before a feature was added keeps
            working without it).
        mean: per-feature mean of the calibration scans (standardisation).
        scale: per-feature standard deviation (standardisation; > 0).
        coef: logistic weights on the standardised features.
        intercept: logistic intercept.
        threshold: confidence at and above which a pose is verified, in [0, 1].
        info: provenance and measured figures (data, counts, precision and coverage at the
            threshold, command).
        source: the file it was read from ("" when made in memory).
    """

    features: tuple[str, ...]
    mean: tuple[float, ...]
    scale: tuple[float, ...]
    coef: tuple[float, ...]
    intercept: float
    threshold: float
    info: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def __post_init__(self) -> None:
        n = len(self.features)
        unknown = [f for f in self.features if f not in FEATURE_NAMES]
        if unknown or len(set(self.features)) != n or n == 0:
            raise ValueError(
                f"features {self.features} must be distinct names of binpose's {FEATURE_NAMES}"
            )
        for name in ("mean", "scale", "coef"):
            vals = tuple(float(v) for v in getattr(self, name))
            if len(vals) != n or not all(math.isfinite(v) for v in vals):
                raise ValueError(f"{name} must hold {n} finite numbers")
            object.__setattr__(self, name, vals)
        if any(s <= 0 for s in self.scale):
            raise ValueError("scale must be positive")
        if not (0.0 <= float(self.threshold) <= 1.0 and math.isfinite(self.intercept)):
            raise ValueError("threshold must be in [0, 1] and the intercept finite")

    def confidence_from_features(self, features: np.ndarray) -> np.ndarray:
        """(N,) confidences in [0, 1] of (N, len(FEATURE_NAMES)) feature rows (every
        feature, in the order of :data:`FEATURE_NAMES`; this calibration's are picked)."""
        f = np.atleast_2d(np.asarray(features, dtype=np.float64))
        if f.shape[1] != len(FEATURE_NAMES):
            raise ValueError(f"features must be (N, {len(FEATURE_NAMES)}), got {f.shape}")
        f = f[:, [FEATURE_NAMES.index(name) for name in self.features]]
        z = (f - np.asarray(self.mean)) / np.asarray(self.scale)
        logit = z @ np.asarray(self.coef) + self.intercept
        return 1.0 / (1.0 + np.exp(-np.clip(logit, -50.0, 50.0)))

    def confidence(self, verification: Verification) -> float:
        """The confidence in [0, 1] of one pose's verification."""
        if verification.turn_margin is None or verification.slide_margins is None:
            raise ValueError(
                "the verification lacks its turn_margin and slide margins "
                "(PoseVerifier.with_margins)"
            )
        return float(self.confidence_from_features(verification.features())[0])

    def verified(self, confidence: float) -> bool:
        """Whether a pose of this confidence is marked verified (never with a threshold of
        1: no precise enough threshold was found on the calibration scans)."""
        return bool(self.threshold < 1.0 and confidence >= self.threshold)

    def to_json(self) -> str:
        d = asdict(self)
        d.pop("source")
        return json.dumps({"format": FORMAT, **d}, indent=2) + "\n"

    def save(self, path: str | Path) -> Path:
        """Write the calibration as JSON (atomically)."""
        path = Path(path)
        atomic_write_text(path, self.to_json())
        return path


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration JSON written by :meth:`Calibration.save`.

    Raises:
        CalibrationError: missing, not JSON, or not a binpose calibration (names the file).
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationError(f"{path}: calibration file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"{path}: not a readable calibration JSON ({exc})") from None
    if isinstance(d, dict) and d.get("format") == "binpose-calibration/1":
        raise CalibrationError(
            f"{path}: a calibration of an earlier binpose (binpose-calibration/1, before "
            "the verification learnt what it cannot see); fit it again with binpose calibrate"
        )
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise CalibrationError(f"{path}: not a binpose calibration (format {FORMAT!r} expected)")
    try:
        return Calibration(
            features=tuple(d["features"]),
            mean=tuple(d["mean"]),
            scale=tuple(d["scale"]),
            coef=tuple(d["coef"]),
            intercept=float(d["intercept"]),
            threshold=float(d["threshold"]),
            info=dict(d.get("info") or {}),
            source=str(path),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: invalid calibration ({exc})") from None


def calibration_path_for(checkpoint: str | Path) -> Path:
    """``<dir>/<stem>.calibration.json`` beside a checkpoint file."""
    p = Path(checkpoint)
    return p.with_name(p.stem + ".calibration.json")


def calibration_for(checkpoint: str | Path | None) -> Calibration:
    """The calibration of a checkpoint: its own file beside it, else binpose's default.

    Raises:
        CalibrationError: a calibration file exists but is broken (never silently ignored).
    """
    if checkpoint is not None:
        own = calibration_path_for(checkpoint)
        if own.is_file():
            return load_calibration(own)
    return load_calibration(DEFAULT_CALIBRATION_PATH)


def choose_threshold(
    confidence: np.ndarray, correct: np.ndarray, target_precision: float = 0.995
) -> tuple[float, float, float]:
    """The lowest confidence threshold at which the kept poses reach the precision.

    Poses are sorted by confidence, most confident first; the threshold is the confidence
    of the last pose of the longest prefix whose share of correct poses is at least
    ``target_precision`` (ties in confidence are kept together).

    Args:
        confidence: (N,) confidences in [0, 1].
        correct: (N,) bool, whether each pose is correct.
        target_precision: the precision asked for, in (0, 1].

    Returns:
        ``(threshold, precision, coverage)`` measured on these poses; ``(1.0, nan, 0.0)``
        ... when no prefix reaches the precision (nothing is verified).
    """
    c = np.asarray(confidence, dtype=np.float64).reshape(-1)
    ok = np.asarray(correct, dtype=bool).reshape(-1)
    if len(c) != len(ok) or len(c) == 0:
        raise ValueError("confidence and correct must be equally long and not empty")
    order = np.argsort(-c, kind="stable")
    c_s, ok_s = c[order], ok[order]
    precision = np.cumsum(ok_s) / np.arange(1, len(c) + 1)
    # a threshold can only sit after the last of a run of equal confidences
    ends = np.r_[c_s[1:] < c_s[:-1], True]
    good = np.nonzero(ends & (precision >= target_precision))[0]
    if len(good) == 0:
        return 1.0, math.nan, 0.0
    k = int(good[-1])
    return float(c_s[k]), float(precision[k]), float((k + 1) / len(c))


def fit_calibration(
    features: np.ndarray,
    correct: np.ndarray,
    target_precision: float = 0.995,
    info: dict[str, Any] | None = None,
    eligible: np.ndarray | None = None,
) -> Calibration:
    """Fit the logistic confidence and choose the verified threshold.

    Args:
        features: (N, F) verification features (order of :data:`FEATURE_NAMES`).
        correct: (N,) bool, whether each pose was correct (see :data:`CORRECT_ROT_DEG`).
        target_precision: precision of the verified poses to aim for.
        info: provenance to store (data root, command, ...).
        eligible: (N,) bool, the poses that can be verified at all (not ambiguous); the
            threshold is chosen among them, the logistic fit sees every pose. None: all.

    Raises:
        CalibrationError: too few poses, or only correct / only wrong ones.
        MissingExtraError: scikit-learn (the calibrate extra) is not installed.
    """

    require("sklearn", "fitting a calibration")
    from sklearn.linear_model import LogisticRegression

    f = np.asarray(features, dtype=np.float64)
    y = np.asarray(correct, dtype=bool)
    if f.ndim != 2 or f.shape[1] != len(FEATURE_NAMES) or len(f) != len(y):
        raise ValueError(f"features must be (N, {len(FEATURE_NAMES)}), got {f.shape}")
    if len(y) < 20 or y.all() or not y.any():
        raise CalibrationError(
            f"calibration needs at least 20 poses, correct and wrong ones; got {len(y)} "
            f"({int(y.sum())} correct)"
        )
    mean = f.mean(axis=0)
    scale = f.std(axis=0)
    scale[scale < 1e-9] = 1.0
    model = LogisticRegression(C=1.0, max_iter=1000)
    model.fit((f - mean) / scale, y)
    cal = Calibration(
        features=FEATURE_NAMES,
        mean=tuple(mean),
        scale=tuple(scale),
        coef=tuple(model.coef_[0]),
        intercept=float(model.intercept_[0]),
        threshold=1.0,
    )
    conf = cal.confidence_from_features(f)
    ok = np.ones(len(y), dtype=bool) if eligible is None else np.asarray(eligible, dtype=bool)
    if ok.shape != y.shape:
        raise ValueError(f"eligible must be ({len(y)},), got {ok.shape}")
    if ok.any():
        threshold, precision, coverage = choose_threshold(conf[ok], y[ok], target_precision)
        coverage *= float(ok.mean())  # of all the candidates
    else:
        threshold, precision, coverage = 1.0, math.nan, 0.0
    meta = {
        **(info or {}),
        "poses": len(y),
        "correct": int(y.sum()),
        "correct_definition": f"rotation < {CORRECT_ROT_DEG:g} deg and translation < "
        f"{CORRECT_T_MM:g} mm",
        "target_precision": float(target_precision),
        "precision_at_threshold": precision,
        "coverage_at_threshold": coverage,
        "ambiguous": int((~ok).sum()),
    }
    return dataclasses.replace(cal, threshold=threshold, info=meta)
