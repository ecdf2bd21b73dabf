"""Evaluation metrics: rotation and translation errors, accuracy curves and mAA.

All computations are float64 numpy; torch tensors are accepted (detached and copied to
the CPU) without this module importing torch. Rotation errors are in **degrees**,
translation errors in **mm**.

mAA follows the image-matching benchmark's reference code, which the paper cites: the
mean of the accuracies at the integer thresholds 1, 2, ..., alpha degrees, where the
accuracy at ``t`` is the share of errors ``< t``. The paper's wording ("normalised area
under the accuracy curve on (0, alpha)") describes the exact integral, a different and
lower number for the same errors (e.g. exponential errors of mean 4 deg: ~0.68 against
~0.63 at 10 deg); ``exact=True`` gives that one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from binpose._deps import import_open3d
from binpose.symmetry import SymmetryGroup
from binpose.transforms import geodesic_deg

__all__ = [
    "BOP_MSSD_THRESHOLDS",
    "accuracy_curve",
    "add_s_mm",
    "ar_mssd",
    "maa",
    "model_diameter_mm",
    "mssd_mm",
    "rotation_error_deg",
    "summarize_rotation_errors",
    "translation_error_mm",
]


def _as_float64(x: ArrayLike, name: str) -> np.ndarray:
    if hasattr(x, "detach") and hasattr(x, "cpu"):  # a torch tensor
        x = x.detach().cpu().double().numpy()
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric array-like, got {type(x).__name__}") from exc


def _symmetry_elements(symmetries: SymmetryGroup | ArrayLike | None) -> np.ndarray:
    """(K, 3, 3) float64 right-acting elements, the identity first (always included)."""
    eye = np.eye(3)[None]
    if symmetries is None:
        return eye
    if isinstance(symmetries, SymmetryGroup):
        els = symmetries.elements
    else:
        els = _as_float64(symmetries, "symmetries")
        if els.ndim == 2:
            els = els[None]
        if els.ndim != 3 or els.shape[1:] != (3, 3):
            raise ValueError(
                f"symmetries must be a SymmetryGroup or (K, 3, 3) matrices, got {els.shape}"
            )
    return np.concatenate((eye, els), axis=0)


def _geodesic_deg(R_pred: np.ndarray, R_gt: np.ndarray) -> np.ndarray:
    """Geodesic angle (degrees): :func:`binpose.transforms.geodesic_deg`."""

    return geodesic_deg(R_pred, R_gt)


def rotation_error_deg(
    R_pred: ArrayLike,
    R_gt: ArrayLike,
    symmetries: SymmetryGroup | ArrayLike | None = None,
) -> np.ndarray:
    """The geodesic rotation error e_RE in degrees, optionally symmetry-aware.

    Args:
        R_pred: (..., 3, 3) predicted rotations R_cam_obj (numpy or torch).
        R_gt: (..., 3, 3) ground-truth rotations (broadcastable with ``R_pred``).
        symmetries: a :class:`~binpose.symmetry.SymmetryGroup` or (K, 3, 3) matrices
            ``S`` acting on the right (``R_gt`` and ``R_gt @ S`` are the same pose). The
            error is the minimum over them; the identity is always included (as in the
            BOP toolkit), so a full group or only its non-trivial elements both work.

    Returns:
        (...) float64 errors in degrees, in [0, 180]. A 0-d array for single matrices.
    """
    Rp = _as_float64(R_pred, "R_pred")
    Rg = _as_float64(R_gt, "R_gt")
    for name, R in (("R_pred", Rp), ("R_gt", Rg)):
        if R.ndim < 2 or R.shape[-2:] != (3, 3):
            raise ValueError(f"{name} must have shape (..., 3, 3), got {R.shape}")
    S = _symmetry_elements(symmetries)  # (K, 3, 3)
    Rg_sym = Rg[..., None, :, :] @ S  # (..., K, 3, 3)
    err = _geodesic_deg(Rp[..., None, :, :], Rg_sym)
    return err.min(axis=-1)


def translation_error_mm(t_pred: ArrayLike, t_gt: ArrayLike) -> np.ndarray:
    """Euclidean distance between translations.

    Args:
        t_pred: (..., 3) predicted translations t_cam_obj, mm (numpy or torch).
        t_gt: (..., 3) ground truth, mm (broadcastable).

    Returns:
        (...) float64 distances in mm.
    """
    tp = _as_float64(t_pred, "t_pred")
    tg = _as_float64(t_gt, "t_gt")
    for name, t in (("t_pred", tp), ("t_gt", tg)):
        if t.ndim < 1 or t.shape[-1] != 3:
            raise ValueError(f"{name} must have shape (..., 3), got {t.shape}")
    return np.linalg.norm(tp - tg, axis=-1)


def _errors(errors_deg: ArrayLike) -> np.ndarray:
    e = _as_float64(errors_deg, "errors_deg").reshape(-1)
    if e.size == 0:
        raise ValueError("errors_deg is empty")
    if np.isnan(e).any():
        raise ValueError(f"errors_deg contains {int(np.isnan(e).sum())} NaN value(s)")
    if (e < 0).any():
        raise ValueError(f"errors_deg must be >= 0, got minimum {e.min()}")
    return e


def accuracy_curve(errors_deg: ArrayLike, thresholds_deg: ArrayLike) -> np.ndarray:
    """The share of errors strictly below each threshold.

    Args:
        errors_deg: (N,) (or any shape, flattened) errors in degrees, >= 0; ``inf``
            counts as a failure.
        thresholds_deg: (T,) thresholds in degrees.

    Returns:
        (T,) float64 fractions in [0, 1].
    """
    e = np.sort(_errors(errors_deg))
    t = _as_float64(thresholds_deg, "thresholds_deg").reshape(-1)
    return np.searchsorted(e, t, side="left") / e.size


def maa(errors_deg: ArrayLike, alpha: float, exact: bool = False) -> float:
    """Mean average accuracy mAA(alpha) of errors in degrees.

    Args:
        errors_deg: (N,) errors in degrees, >= 0.
        alpha: the cut-off in degrees; an integer >= 1 unless ``exact``.
        exact: ``False`` (default, the paper's numbers): mean of the accuracies at the
            integer thresholds 1..alpha. ``True``: the normalised integral
            ``(1/alpha) * int_0^alpha acc(t) dt`` = mean of ``max(0, 1 - e/alpha)``.

    Returns:
        mAA in [0, 1].
    """
    e = _errors(errors_deg)
    if exact:
        if not (np.isfinite(alpha) and alpha > 0):
            raise ValueError(f"alpha must be > 0, got {alpha}")
        return float(np.clip(1.0 - e / alpha, 0.0, 1.0).mean())
    if not (np.isfinite(alpha) and float(alpha).is_integer() and alpha >= 1):
        raise ValueError(f"alpha must be an integer >= 1 (degrees), got {alpha}")
    thresholds = np.arange(1, int(alpha) + 1, dtype=np.float64)
    return float(accuracy_curve(e, thresholds).mean())


def summarize_rotation_errors(errors_deg: ArrayLike) -> dict[str, float]:
    """Mean, median (degrees) and mAA at 5, 10 and 20 degrees (threshold mean) of errors.

    Args:
        errors_deg: (N,) errors in degrees.

    Returns:
        ``{"mean", "median", "maa5", "maa10", "maa20"}`` as floats.
    """
    e = _errors(errors_deg)
    return {
        "mean": float(e.mean()),
        "median": float(np.median(e)),
        "maa5": maa(e, 5),
        "maa10": maa(e, 10),
        "maa20": maa(e, 20),
    }


# -- BOP's pose-error functions (Hodaň et al., BOP challenge) ---------------------------------
BOP_MSSD_THRESHOLDS = np.arange(0.05, 0.51, 0.05)
"""Thresholds of BOP's AR_MSSD, as fractions of the object's diameter."""


def model_diameter_mm(points_mm: ArrayLike) -> float:
    """The largest distance between two points of a model (BOP's ``diameter``), mm.

    Args:
        points_mm: (N, 3) model points (vertices), model frame, mm.
    """
    from scipy.spatial import ConvexHull, QhullError

    p = _as_float64(points_mm, "points_mm").reshape(-1, 3)
    try:  # the farthest pair lies on the convex hull
        p = p[ConvexHull(p).vertices]
    except (QhullError, ValueError):  # flat or tiny: use all points
        pass
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    return float(d.max())


def add_s_mm(
    R_est: ArrayLike,
    t_est: ArrayLike,
    R_gt: ArrayLike,
    t_gt: ArrayLike,
    points_mm: ArrayLike,
    surface: tuple[ArrayLike, ArrayLike] | None = None,
) -> float:
    """ADD-S (BOP's ``e_ADI``): the mean distance from each model point at the estimated
    pose to the closest point of the model at the ground-truth pose, mm.

    Indifferent to the object's symmetries (and so to the bin's 180-degree turn). BOP takes
    the closest *vertex* of a dense scanned mesh; for a coarse mesh (a box bin has a few
    dozen vertices) that overstates every error by the sampling gap, so with ``surface``
    the distance is to the closest point of the mesh's surface (open3d ray-casting
    scene), the limit of BOP's definition for an ever denser mesh.

    Args:
        R_est, t_est: (3, 3) rotation and (3,) translation (mm) of the estimate, model ->
            camera (or any common frame).
        R_gt, t_gt: the ground truth, same frame.
        points_mm: (N, 3) points sampled on the model, model frame, mm.
        surface: ``(vertices (V, 3) mm, triangles (F, 3) int)`` of the model, model frame;
            None: the closest of ``points_mm`` at the ground-truth pose.
    """
    p = _as_float64(points_mm, "points_mm").reshape(-1, 3)
    Rg, tg = _as_float64(R_gt, "R_gt"), _as_float64(t_gt, "t_gt").reshape(3)
    est = p @ _as_float64(R_est, "R_est").T + _as_float64(t_est, "t_est").reshape(3)
    if surface is None:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(p @ Rg.T + tg).query(est, k=1)
        return float(np.mean(dist))

    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    vertices, triangles = surface
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(vertices, dtype=np.float32)),
        o3d.core.Tensor(np.asarray(triangles, dtype=np.uint32)),
    )
    q = (est - tg) @ Rg  # the estimate's points in the ground truth's model frame
    dist = scene.compute_distance(o3d.core.Tensor(q.astype(np.float32))).numpy()
    return float(np.mean(dist))


def mssd_mm(
    R_est: ArrayLike,
    t_est: ArrayLike,
    R_gt: ArrayLike,
    t_gt: ArrayLike,
    vertices_mm: ArrayLike,
    symmetries: SymmetryGroup | ArrayLike | None = None,
) -> float:
    """MSSD (BOP): the maximum symmetry-aware surface distance, mm.

    ``min over S of max over vertices v of ||(R_est v + t_est) - (R_gt S v + t_gt)||``, with
    S over the object's symmetry group (right-acting, model frame; the identity included).

    Args:
        R_est, t_est: (3, 3) and (3,) mm, the estimate (model -> camera).
        R_gt, t_gt: the ground truth, same frame.
        vertices_mm: (N, 3) the model's vertices, model frame, mm.
        symmetries: the symmetry group (e.g. ``BIN_SYMMETRY``), or None.
    """
    v = _as_float64(vertices_mm, "vertices_mm").reshape(-1, 3)
    est = v @ _as_float64(R_est, "R_est").T + _as_float64(t_est, "t_est").reshape(3)
    Rg, tg = _as_float64(R_gt, "R_gt"), _as_float64(t_gt, "t_gt").reshape(3)
    best = np.inf
    for S in _symmetry_elements(symmetries):
        gt = v @ (Rg @ S).T + tg
        best = min(best, float(np.max(np.linalg.norm(est - gt, axis=1))))
    return best


def ar_mssd(mssd: ArrayLike, diameter_mm: float) -> float:
    """BOP's average recall of MSSD: the mean over thresholds 0.05, 0.10, ..., 0.50 of the
    diameter of the share of errors below the threshold.

    Args:
        mssd: (N,) MSSD errors, mm.
        diameter_mm: the object's diameter, mm (per scan when the models differ: pass the
            errors already divided by their diameters and ``diameter_mm=1``).
    """
    e = _as_float64(mssd, "mssd").reshape(-1)
    if e.size == 0:
        return float("nan")
    return float(np.mean([(e < t * diameter_mm).mean() for t in BOP_MSSD_THRESHOLDS]))
