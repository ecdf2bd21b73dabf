"""Refine a bin pose with point-to-plane ICP against the bin model.

The network's rotation is good to a few tens of degrees; ICP turns that into a sub-degree
pose where the initial pose lies in ICP's basin of convergence. The steps:

1. **Crop** the scan's valid points to the bin's bounding box, expanded by a margin, in
   the bin frame of the initial pose and of its symmetric equivalents (the union; one
   box when the model's origin lies on the symmetry axis, as in the dataset). Everything
   else, the floor and other objects far from the bin, cannot help.
2. **Down-sample** the crop on a voxel grid (open3d) so that run time does not grow with the
   scanner's resolution; coarse stages use a coarser grid (``pyramid_ratio`` x distance).
3. For every symmetric equivalent of the initial pose (``R @ S`` for ``S`` in the bin's
   symmetry group; for a rectangular bin ``R`` and ``R @ diag(-1, -1, 1)``): keep the
   sampled model points that the camera would see at that pose (ray casting against the
   posed mesh: the scanner sees the rim, the inside and the near outer walls, never the
   outer bottom nor what the near wall hides), and run point-to-plane ICP
   (:func:`point_to_plane_icp`: open3d's legacy algorithm computed in numpy with a scipy
   k-d tree, so the same input gives the same bits on every run) coarse to fine (max
   correspondence distances 100 -> 50 -> 20 -> 8 mm; the 100 mm stage
   catches network translations that are several cm off: on the accuracy benchmark's
   4-epoch networks it raised the share of poses refined to < 1 deg from 0.33 to 0.49
   (svd9d) and from 0.26 to 0.36 (gs6d) against 50 -> 20 -> 8 mm).
   The scan is ICP's *source* and the model its *target*, so the target's normals are
   the mesh's exact face normals, not estimates from noisy points (point-to-plane
   residuals do not depend on the normals' sign, so the mesh's winding does not matter).
4. **Score** the initial pose and every ICP result the same way (:func:`fit_score`): the
   truncated least-squares cost of the cropped scan points against the whole model at a
   fixed distance ``tau`` (the finest ICP distance),
   ``cost = fitness * rmse**2 + (1 - fitness) * tau**2`` (mm²), where ``fitness`` is the
   share of crop points within ``tau`` of the model and ``rmse`` their RMS distance. A
   point explained well costs its squared residual, one not explained costs ``tau**2``, so
   the cost falls exactly when more points are explained or the explained ones fit closer;
   it is the one number that weighs "fitness up" against "RMSE down".
5. **Choose**: :func:`binpose.refine.select.refine_and_select` verifies every ICP result
   against the scan and keeps the best-verified pose. (The first ICP of binpose kept the
   lowest cost when it beat the initial pose's by ``min_relative_gain``; that baseline
   lives on in ``bench/baseline_icp.py`` for the benchmarks that compare against it.)

Frames and units: points in the camera frame, mm; ``T_cam_bin`` maps bin-model
coordinates (mm) to camera coordinates (mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from binpose._deps import import_open3d
from binpose.refine.bin_model import BinModel, sample_bin_model
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup
from binpose.transforms import apply, checked_transform, invert, orthonormalize, with_rotation

if TYPE_CHECKING:
    from types import ModuleType

    from open3d.pybind.geometry import PointCloud
    from scipy.spatial import cKDTree

__all__ = [
    "FitScore",
    "IcpConfig",
    "IcpProblem",
    "crop_mask",
    "crop_points_to_bin",
    "fit_score",
    "point_to_plane_icp",
    "symmetric_starts",
    "visible_model_points",
]


@dataclass(frozen=True)
class IcpConfig:
    """Parameters of the ICP stages (:class:`IcpProblem`; all distances in mm).

    Attributes:
        distances_mm: max correspondence distances of the coarse-to-fine ICP stages.
        max_iterations: ICP iterations per stage.
        crop_margin_mm: how far outside the bin's box (initial pose) scan points are kept.
        voxel_mm: voxel size of the scan's down-sampling (0 disables it).
        model_points: points sampled on the bin model's surface.
        min_points: fewer cropped scan points than this and ICP is not attempted.
        score_distance_mm: ``tau`` of :func:`fit_score`; None uses the finest stage's.
        min_relative_gain: the first ICP's acceptance rule (``bench/baseline_icp.py``):
            keep the result only when ``cost < initial_cost * (1 - gain)``.
        robust_kernel_mm: width of an optional Tukey robust kernel (mm); each stage uses
            ``min(stage distance, robust_kernel_mm)``. 0 (the default) disables it.
        pyramid_ratio: a stage of distance ``d`` runs on the crop down-sampled to
            ``max(voxel_mm, pyramid_ratio * d)`` (coarse stages are cheaper); 0 disables it.
        max_points: when the ``voxel_mm`` grid leaves more crop points than this (a fine
            scan of a large bin: 516 x 386 and up, or a near bin), the grid is made coarser
            by the square root of the excess, which leaves about this many (within some
            10 % on the condition roots), so that ICP's cost stops growing with the
            scanner's resolution; 0 keeps ``voxel_mm`` whatever the count.
        seed: seed of the model sampling (results are deterministic).
    """

    distances_mm: tuple[float, ...] = (100.0, 50.0, 20.0, 8.0)
    max_iterations: int = 30
    crop_margin_mm: float = 100.0
    voxel_mm: float = 5.0
    model_points: int = 20000
    min_points: int = 200
    score_distance_mm: float | None = None
    min_relative_gain: float = 0.01
    robust_kernel_mm: float = 0.0
    pyramid_ratio: float = 0.25
    max_points: int = 12_000
    seed: int = 0

    def __post_init__(self) -> None:
        d = tuple(float(x) for x in self.distances_mm)
        if not d or any(not np.isfinite(x) or x <= 0 for x in d):
            raise ValueError(f"distances_mm must be positive, got {self.distances_mm}")
        object.__setattr__(self, "distances_mm", d)
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if self.crop_margin_mm < 0 or self.voxel_mm < 0:
            raise ValueError("crop_margin_mm and voxel_mm must be >= 0")
        if self.max_points < 0:
            raise ValueError(f"max_points must be >= 0, got {self.max_points}")
        if not 0 <= self.min_relative_gain < 1:
            raise ValueError(f"min_relative_gain must be in [0, 1), got {self.min_relative_gain}")

    @property
    def tau_mm(self) -> float:
        """The distance at which fits are scored (mm)."""
        return float(self.score_distance_mm or self.distances_mm[-1])


@dataclass(frozen=True)
class FitScore:
    """How well a pose explains the cropped scan points (see :func:`fit_score`).

    Attributes:
        fitness: share of crop points within ``tau_mm`` of the model, in [0, 1].
        rmse_mm: RMS distance of those inlier points (mm); 0 when there is none.
        cost_mm2: truncated least-squares cost ``fitness * rmse² + (1 - fitness) * tau²``.
        tau_mm: the truncation distance (mm).
    """

    fitness: float
    rmse_mm: float
    cost_mm2: float
    tau_mm: float


def crop_mask(
    points_cam: np.ndarray, T_cam_bin: np.ndarray, bounds_mm: np.ndarray, margin_mm: float
) -> np.ndarray:
    """Which points lie in the bin's box, expanded by a margin, in the bin frame of a pose.

    Args:
        points_cam: (N, 3) points, camera frame, mm.
        T_cam_bin: (4, 4) pose, bin -> camera, mm.
        bounds_mm: (2, 3) ``[min, max]`` of the bin model in its frame, mm.
        margin_mm: expansion of the box on every side, mm.

    Returns:
        (N,) bool mask.
    """
    points_cam = np.asarray(points_cam, dtype=np.float64)
    if points_cam.ndim != 2 or points_cam.shape[1] != 3:
        raise ValueError(f"points_cam must be (N, 3), got {points_cam.shape}")
    T = checked_transform(T_cam_bin, "T_cam_bin")
    b = np.asarray(bounds_mm, dtype=np.float64)
    if b.shape != (2, 3):
        raise ValueError(f"bounds_mm must be (2, 3) [min, max], got {b.shape}")
    p_bin = (points_cam - T[:3, 3]) @ T[:3, :3]  # R^T (p - t), row form
    return np.all((p_bin >= b[0] - margin_mm) & (p_bin <= b[1] + margin_mm), axis=1)


def crop_points_to_bin(
    points_cam: np.ndarray, T_cam_bin: np.ndarray, bounds_mm: np.ndarray, margin_mm: float
) -> np.ndarray:
    """The points of :func:`crop_mask`: (M, 3) float64, camera frame, mm."""
    points_cam = np.asarray(points_cam, dtype=np.float64)
    return points_cam[crop_mask(points_cam, T_cam_bin, bounds_mm, margin_mm)]


def visible_model_points(
    model: BinModel, T_cam_bin: np.ndarray, points_bin: np.ndarray, tol_mm: float = 1.0
) -> np.ndarray:
    """Which model points a camera at the origin sees when the bin stands at ``T_cam_bin``.

    A ray is cast from the camera centre towards each point through the posed mesh (open3d
    ``RaycastingScene``); the point is visible when nothing of the bin lies in front of it
    (the first hit is within ``tol_mm`` of it). This removes the outer bottom, the far side
    of the outer walls and the parts of the inside hidden behind the near wall, whatever
    the mesh's triangle winding.

    Args:
        model: the bin mesh (bin frame, mm).
        T_cam_bin: (4, 4) the bin's pose, bin -> camera, mm.
        points_bin: (N, 3) points on the model's surface, bin frame, mm.
        tol_mm: how far in front of a point a hit may lie and still count as the point.

    Returns:
        (N,) bool mask of the visible points.
    """

    o3d = import_open3d()
    T = checked_transform(T_cam_bin, "T_cam_bin")
    v_cam = apply(T, model.vertices)
    p_cam = apply(T, points_bin)
    dist = np.linalg.norm(p_cam, axis=1)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(v_cam.astype(np.float32)),
        o3d.core.Tensor(model.triangles.astype(np.uint32)),
    )
    rays = np.zeros((len(p_cam), 6), dtype=np.float32)
    rays[:, 3:] = p_cam / np.maximum(dist, 1e-9)[:, None]
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return (t_hit >= dist - tol_mm) & (dist > 0)


def _pcd(o3d: ModuleType, points: np.ndarray, normals: np.ndarray | None = None) -> PointCloud:
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64))
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals, dtype=np.float64))
    return pcd


def _score(source: np.ndarray, tree: cKDTree, T_target_source: np.ndarray, tau: float) -> FitScore:
    """The :class:`FitScore` of the (N, 3) ``source`` points moved by ``T_target_source``
    against the target points of ``tree`` (a ``scipy.spatial.cKDTree``): a point within
    ``tau`` mm of its nearest target point is an inlier (open3d's
    ``evaluate_registration``, with the target's tree built once, not per call)."""
    d, _ = tree.query(apply(T_target_source, source), k=1, distance_upper_bound=tau)
    inliers = d[np.isfinite(d)]
    fitness = len(inliers) / len(source) if len(source) else 0.0
    rmse = float(np.sqrt(np.mean(inliers**2))) if len(inliers) else 0.0
    return FitScore(
        fitness=fitness,
        rmse_mm=rmse,
        cost_mm2=fitness * rmse**2 + (1.0 - fitness) * tau**2,
        tau_mm=tau,
    )


CYCLE_STATES = 4
"""How many past iterations :func:`point_to_plane_icp` compares with to see that it has
converged (1: open3d's rule; 4 catches the cycles of 2 to 4 states seen in the coarse
stages)."""


def _euler_zyx_update(x: np.ndarray) -> np.ndarray:
    """(4, 4) transform of a point-to-plane step ``x = (a, b, c, tx, ty, tz)``: rotation
    ``Rz(c) Ry(b) Rx(a)`` (radians), translation mm (open3d's ``TransformVector6dToMatrix4d``)."""
    a, b, c = x[:3]
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    T = np.eye(4)
    T[:3, :3] = [
        [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
        [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
        [-sb, cb * sa, cb * ca],
    ]
    T[:3, 3] = x[3:]
    return T


def point_to_plane_icp(
    source: np.ndarray,
    target: np.ndarray,
    target_normals: np.ndarray,
    max_distance_mm: float,
    T_init: np.ndarray,
    *,
    tree: cKDTree | None = None,
    tukey_mm: float = 0.0,
    max_iterations: int = 30,
    tolerance: float = 1e-5,
) -> tuple[np.ndarray, float, float]:
    """Point-to-plane ICP of ``source`` onto ``target``: open3d's legacy ``registration_icp``
    (same correspondences, Gauss-Newton step, update parametrisation and stopping rule),
    computed in numpy so that it is **bit-reproducible** run to run.

    open3d sums the normal equations in OpenMP threads sized by the CPUs the process may
    use (not ``OMP_NUM_THREADS``), so its sums change in the last bits from run to run; from
    a start whose correspondences lie on few planes the ill-conditioned 6x6 solve amplifies
    that to tens of millimetres. Here every sum runs in one fixed order.

    Args:
        source: (N, 3) points to move (the scan crop), frame F, mm.
        target: (M, 3) model points, frame G, mm.
        target_normals: (M, 3) unit normals of ``target``.
        max_distance_mm: correspondence distance: a source point pairs with its nearest
            target point when closer than this.
        T_init: (4, 4) initial transform F -> G.
        tree: a ``scipy.spatial.cKDTree`` of ``target`` (built when None).
        tukey_mm: width of a Tukey robust kernel on the residuals (0: plain least squares).
        max_iterations: at most this many steps.
        tolerance: stop when fitness and inlier RMSE both come within this of those of
            one of the last :data:`CYCLE_STATES` iterations: the previous one (open3d's
            rule: converged to a point), or an earlier one (converged to a cycle: with a
            large correspondence distance the matches can flip back and forth between a
            few sets for ever, a waste of every further iteration).

    Returns:
        ``(T, fitness, rmse_mm)``: the (4, 4) transform F -> G, the share of source points
        with a correspondence at the end and their RMS distance (mm; 0 without any).
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(target) if tree is None else tree
    T = np.asarray(T_init, dtype=np.float64).copy()
    pts = apply(T, source)

    def match(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        d, idx = tree.query(p, k=1, distance_upper_bound=max_distance_mm)
        ok = np.isfinite(d)
        n = int(ok.sum())
        fitness = n / len(p) if len(p) else 0.0
        rmse = float(np.sqrt(np.sum(d[ok] ** 2) / n)) if n else 0.0
        return ok, idx, fitness, rmse

    ok, idx, fitness, rmse = match(pts)
    recent = [(fitness, rmse)]  # the last states: a return to one of them is a cycle
    for _ in range(max_iterations):
        if not ok.any():
            break  # no correspondence: open3d's step is the identity, and it stops
        s, q, n = pts[ok], target[idx[ok]], target_normals[idx[ok]]
        r = np.einsum("ij,ij->i", s - q, n)
        J = np.concatenate([np.cross(s, n), n], axis=1)  # (K, 6)
        w = np.ones_like(r)
        if tukey_mm > 0:
            w = (1.0 - np.minimum(1.0, np.abs(r) / tukey_mm) ** 2) ** 2
        JTJ = np.einsum("ki,k,kj->ij", J, w, J)
        JTr = np.einsum("ki,k,k->i", J, w, r)
        try:
            x = np.linalg.solve(JTJ, -JTr)
        except np.linalg.LinAlgError:
            break  # singular normal equations: no step (open3d: the identity)
        if not np.all(np.isfinite(x)):
            break
        step = _euler_zyx_update(x)
        T = step @ T
        pts = apply(step, pts)
        ok, idx, fitness, rmse = match(pts)
        converged = any(
            abs(fitness - f) < tolerance and abs(rmse - r) < tolerance for f, r in recent
        )
        if converged:
            break
        recent = [*recent[-(CYCLE_STATES - 1) :], (fitness, rmse)]
    return T, fitness, rmse


def fit_score(
    points_cam: np.ndarray,
    T_cam_bin: np.ndarray,
    model: BinModel,
    tau_mm: float,
    model_points: int = 20000,
    seed: int = 0,
) -> FitScore:
    """Score how well ``T_cam_bin`` places the bin model on the given scan points.

    Args:
        points_cam: (N, 3) scan points, camera frame, mm (usually already cropped).
        T_cam_bin: (4, 4) pose to score, bin -> camera, mm.
        model: the bin model.
        tau_mm: truncation distance, mm.
        model_points: points sampled on the model.
        seed: sampling seed.

    Returns:
        The :class:`FitScore` (fitness, inlier RMSE, truncated least-squares cost).
    """
    _, _, tree = _model_samples(model, model_points, seed)
    T = checked_transform(T_cam_bin, "T_cam_bin")
    points = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    return _score(points, tree, invert(T), float(tau_mm))


def _model_samples(model: BinModel, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, cKDTree]:
    """``(points, normals, tree)``: :func:`sample_bin_model` of ``model`` and the
    ``cKDTree`` of the points, made once per (model, n, seed) and kept on the immutable
    model (read-only arrays), so that every scan of a bin reuses them."""
    cache = model.cache("icp_samples")
    key = (int(n), int(seed))
    if key not in cache:
        from scipy.spatial import cKDTree

        points, normals = sample_bin_model(model, n, seed)
        points.setflags(write=False)
        normals.setflags(write=False)
        cache[key] = points, normals, cKDTree(points)
    return cache[key]


class IcpProblem:
    """One scan prepared for ICP from any number of starts (crop, voxel pyramid, model).

    Building it does the per-scan work once: the crop of the scan to the union of the
    starts' bin boxes, its voxel down-sampling and pyramid, and the model's sampled points
    and normals. :meth:`run` then refines one start and :meth:`score` scores any pose, all
    on the same points, so costs are comparable across starts.

    Args:
        points_cam: (N, 3) scan points, camera frame, mm; non-finite and (0, 0, 0) dropped.
        starts: (4, 4) poses ``T_cam_bin`` (bin -> camera, mm) whose boxes define the crop.
        model: the bin model (bin frame, mm).
        config: ICP parameters.
    """

    def __init__(
        self,
        points_cam: np.ndarray,
        starts: list[np.ndarray],
        model: BinModel,
        config: IcpConfig | None = None,
    ) -> None:
        self.config = cfg = config or IcpConfig()
        self.model = model
        self.o3d = o3d = import_open3d()
        pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        pts = pts[np.all(np.isfinite(pts), axis=1) & np.any(pts != 0, axis=1)]
        # a ball around each start's box first (one distance per point), then the box on
        # the points inside it: the same crop, at a fraction of the cost for a large scan
        lo, hi = model.bounds[0] - cfg.crop_margin_mm, model.bounds[1] + cfg.crop_margin_mm
        centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2 + 1e-6
        keep = np.zeros(len(pts), dtype=bool)
        for T_start in starts:
            T = checked_transform(T_start, "start")
            near = np.flatnonzero(
                np.sum((pts - (T[:3, :3] @ centre + T[:3, 3])) ** 2, axis=1) <= radius**2
            )
            keep[near[crop_mask(pts[near], T, model.bounds, cfg.crop_margin_mm)]] = True
        crop = pts[keep]
        source = _pcd(o3d, crop)
        self.voxel_mm = cfg.voxel_mm
        if cfg.voxel_mm > 0 and len(crop) > 0:
            source = source.voxel_down_sample(cfg.voxel_mm)
            if cfg.max_points > 0 and len(source.points) > cfg.max_points:
                # a fine scan of a large bin: a grid as much coarser as holds about
                # max_points (a surface's points fall with the voxel squared, where the
                # scan is denser than the grid)
                self.voxel_mm *= math.sqrt(len(source.points) / cfg.max_points) * 1.05
                source = _pcd(o3d, crop).voxel_down_sample(self.voxel_mm)
        self.source = source
        self.source_points = np.asarray(source.points, dtype=np.float64)
        self.n_points = len(source.points)
        self.enough_points = self.n_points >= cfg.min_points
        self.tau_mm = cfg.tau_mm
        if not self.enough_points:
            return
        self.model_points, self.model_normals, self.full_tree = _model_samples(
            model, cfg.model_points, cfg.seed
        )
        # coarse stages work on a coarser copy of the crop (a voxel pyramid): a stage with
        # correspondence distance d needs no finer detail than about d / 4
        self.pyramid = {}
        for dist in cfg.distances_mm:
            v = max(self.voxel_mm, dist * cfg.pyramid_ratio) if cfg.pyramid_ratio > 0 else 0.0
            if v <= self.voxel_mm:
                self.pyramid[dist] = source
            else:
                coarse = source.voxel_down_sample(v)
                self.pyramid[dist] = coarse if len(coarse.points) >= cfg.min_points else source
        self.pyramid_points = {
            d: np.asarray(pcd.points, dtype=np.float64) for d, pcd in self.pyramid.items()
        }

    def score(self, T_cam_bin: np.ndarray) -> FitScore:
        """The truncated least-squares :class:`FitScore` of a pose on the cropped points."""
        T = checked_transform(T_cam_bin, "T_cam_bin")
        return _score(self.source_points, self.full_tree, invert(T), self.tau_mm)

    def run(self, T_start: np.ndarray) -> tuple[np.ndarray, FitScore]:
        """Coarse-to-fine point-to-plane ICP from one start.

        Args:
            T_start: (4, 4) start pose ``T_cam_bin``, bin -> camera, mm.

        Returns:
            ``(T_cam_bin, score)``: the refined (4, 4) pose (rotation re-orthonormalised)
            and its :class:`FitScore` on the whole model.
        """
        if not self.enough_points:
            raise ValueError(f"only {self.n_points} scan points near the bin; ICP cannot run")
        from scipy.spatial import cKDTree

        cfg = self.config
        T_start = checked_transform(T_start, "T_start")
        mp, mn = self.model_points, self.model_normals
        # the model points the scanner could see from this start (self-occlusion)
        visible = visible_model_points(self.model, T_start, mp)
        if visible.sum() >= 3:
            mp, mn = mp[visible], mn[visible]
        tree = cKDTree(mp)
        T_bin_cam = invert(T_start)
        for dist in cfg.distances_mm:
            T, _, _ = point_to_plane_icp(
                self.pyramid_points[dist],
                mp,
                mn,
                dist,
                T_bin_cam,
                tree=tree,
                tukey_mm=min(dist, cfg.robust_kernel_mm) if cfg.robust_kernel_mm > 0 else 0.0,
                max_iterations=cfg.max_iterations,
            )
            if np.all(np.isfinite(T)):
                T_bin_cam = T
        score = _score(self.source_points, self.full_tree, T_bin_cam, self.tau_mm)
        T_ref = invert(T_bin_cam)
        # re-orthonormalise (ICP's transforms are rigid up to round-off)
        return with_rotation(T_ref, orthonormalize(T_ref[:3, :3])), score


def symmetric_starts(T: np.ndarray, symmetry: SymmetryGroup = BIN_SYMMETRY) -> list[np.ndarray]:
    """``T`` with its rotation replaced by ``R @ S`` for each element S of the group.

    Args:
        T: (4, 4) pose ``T_cam_bin``, bin -> camera, mm.
        symmetry: the bin's symmetry group (bin frame).

    Returns:
        One (4, 4) pose per group element, the identity's first.
    """
    T = checked_transform(T, "T")
    return [with_rotation(T, T[:3, :3] @ S) for S in symmetry.elements]
