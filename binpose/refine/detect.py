"""Pose hypotheses from the scan itself: the bin as a box standing on a plane.

The network's pose is the refinement's usual start. Where it is far off (a far or steep
view: 180-650 mm, or a rotation 15-95 degrees off) ICP from it never reaches the bin, and
a grid of translation starts around it is both too slow and too short-sighted
(``bench/probe_translation_starts.py``). This module finds the bin in the scan without the
network's translation:

1. the support plane: the largest planes of the scan (RANSAC on a sample, refitted by
   least squares on their inliers), each oriented toward the camera;
2. what stands on it: the pixels between ``min_height_mm`` and the bin's height plus
   ``above_margin_mm`` above the plane, closed and split into connected image regions,
   the largest first;
3. each region's footprint: its points projected onto the plane and the sides of their
   minimum-area rectangle (OpenCV's ``minAreaRect``);
4. hypotheses: the bin standing on the plane (z along the plane's normal, its bottom on
   the plane) at the middle of the region's extent, its long side along either side of
   the rectangle or along the network's x axis levelled onto the plane; where the region
   is shorter than the bin along a side (the bin partly out of view, or a wall hidden),
   the centre also moved by the missing length either way along that side.

The caller (:func:`binpose.refine.select.refine_and_select`) verifies every hypothesis
without ICP (a few ms each), refines the best few with ICP and lets the verification
choose among them and the usual candidates. It does so only where the usual candidates do
not verify, so a scan the network already pins down costs nothing more.

The RANSAC is written out (numpy) rather than open3d's ``segment_plane``: it must be
deterministic for a given scan (poses are reproducible), and it scores every random
triple's plane in one vectorised pass.

Frames and units: points in the camera frame, mm (the camera at the origin); poses
``T_cam_bin`` (4, 4), bin -> camera, mm; the model in the bin frame, mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from binpose.refine.bin_model import BinModel

__all__ = ["DetectConfig", "Plane", "box_hypotheses", "support_planes"]


@dataclass(frozen=True)
class DetectConfig:
    """Parameters of :func:`box_hypotheses` (distances in mm).

    Attributes:
        sample_points: valid points sampled for the plane search.
        plane_distance_mm: a point within this of a plane is its inlier.
        plane_trials: random point triples tried per plane.
        max_planes: planes searched (each removes its inliers before the next).
        min_plane_share: a plane needs at least this share of the sample.
        min_height_mm: a point this far above the support plane stands on it.
        above_margin_mm: and no higher than the bin's height plus this.
        max_regions: the largest regions standing on a plane that are tried.
        min_region_pixels: a smaller region is not a bin.
        max_extent: a region longer than this x the bin's side (under a heading) is not
            the bin (the floor, a wall or several things together).
        whole_side: one of its sides must be at least this x the bin's (the whole of one
            side of the bin in view) ...
        min_extent: ... and the other at least this x the bin's (about half the bin in
            the image at least).
        refine: hypotheses (best verification scores) that the caller refines by ICP.
        max_unseeable_share: a refined hypothesis with more of its model's pixels than
            this out of the image or unseeable is dropped: the scan does not show that it
            is the bin (a corner of a larger box at the image's edge fits as well as a
            bin's), and the calibration, fitted without box hypotheses, never judged such
            poses. The network's own candidates keep the calibration's judgement.
        seed: seed of the sampling and of RANSAC (results are deterministic).
    """

    sample_points: int = 20_000
    plane_distance_mm: float = 8.0
    plane_trials: int = 300
    max_planes: int = 2
    min_plane_share: float = 0.08
    min_height_mm: float = 25.0
    above_margin_mm: float = 80.0
    max_regions: int = 2
    min_region_pixels: int = 60
    max_extent: float = 1.25
    whole_side: float = 0.85
    min_extent: float = 0.45
    refine: int = 3
    max_unseeable_share: float = 0.5
    seed: int = 0


@dataclass(frozen=True)
class Plane:
    """A plane ``{p : n . p = d}`` in the camera frame.

    Attributes:
        normal: (3,) unit normal, camera frame, pointing toward the camera (``d < 0``).
        offset_mm: ``d``, mm.
        share: the share of the sampled points within the inlier distance.
    """

    normal: np.ndarray
    offset_mm: float
    share: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed height (mm) of (N, 3) camera-frame points above the plane (toward
        the camera positive)."""
        return points @ self.normal - self.offset_mm


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane of (N >= 3, 3) points: (unit normal toward the camera, d)."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    n = vt[2]
    d = float(n @ centre)
    if d > 0:  # the camera (the origin) on the positive side: n . 0 - d > 0
        n, d = -n, -d
    return n, d


def support_planes(points: np.ndarray, cfg: DetectConfig | None = None) -> list[Plane]:
    """The largest planes of a point cloud, the largest first.

    Args:
        points: (N, 3) valid scan points, camera frame, mm.
        cfg: the search's parameters.

    Returns:
        Up to :attr:`DetectConfig.max_planes` planes, each with at least
        :attr:`DetectConfig.min_plane_share` of the sample.
    """
    cfg = cfg or DetectConfig()
    rng = np.random.default_rng(cfg.seed)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) > cfg.sample_points:
        pts = pts[rng.choice(len(pts), cfg.sample_points, replace=False)]
    n_total = len(pts)
    planes: list[Plane] = []
    for _ in range(cfg.max_planes):
        if len(pts) < max(3.0, cfg.min_plane_share * n_total):
            break
        tri = pts[rng.integers(0, len(pts), size=(cfg.plane_trials, 3))]  # (K, 3, 3)
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(normals, axis=1)
        ok = norm > 1e-6
        if not ok.any():
            break
        normals, tri = normals[ok] / norm[ok, None], tri[ok]
        offsets = np.einsum("kj,kj->k", normals, tri[:, 0])
        # inlier counts of every trial plane, in chunks to bound the memory
        counts = np.zeros(len(normals), dtype=np.int64)
        for s in range(0, len(normals), 50):
            dist = np.abs(pts @ normals[s : s + 50].T - offsets[s : s + 50])
            counts[s : s + 50] = (dist < cfg.plane_distance_mm).sum(axis=0)
        k = int(np.argmax(counts))
        inliers = np.abs(pts @ normals[k] - offsets[k]) < cfg.plane_distance_mm
        if inliers.sum() < cfg.min_plane_share * n_total:
            break
        n, d = _fit_plane(pts[inliers])
        inliers = np.abs(pts @ n - d) < cfg.plane_distance_mm
        planes.append(Plane(n, d, float(inliers.sum()) / n_total))
        pts = pts[~inliers]
    return planes


def _regions(mask: np.ndarray, cfg: DetectConfig) -> list[np.ndarray]:
    """The largest connected regions of an (H, W) bool mask (after a small closing), as
    (H, W) bool masks (the mask's own pixels), the largest first."""
    import cv2

    h, w = mask.shape
    k = max(3, round(min(h, w) / 60) | 1)
    closed = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((k, k), np.uint8))
    _, labels, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8)
    order = np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1
    out = []
    for i in order[: cfg.max_regions]:
        region = (labels == i) & mask
        if region.sum() >= cfg.min_region_pixels:
            out.append(region)
    return out


def _frame(normal: np.ndarray, x_dir: np.ndarray) -> np.ndarray | None:
    """The rotation (3, 3) with z = ``normal`` and x = ``x_dir`` levelled onto the plane
    (None when ``x_dir`` is along the normal)."""
    x = x_dir - (x_dir @ normal) * normal
    nx = float(np.linalg.norm(x))
    if nx < 1e-6:
        return None
    x = x / nx
    return np.stack([x, np.cross(normal, x), normal], axis=1)


def _pose(R: np.ndarray, bottom_at: np.ndarray, model: BinModel) -> np.ndarray:
    """The pose (4, 4) of the bin with rotation ``R`` (3, 3) whose bottom's centre lies at
    ``bottom_at`` (3,) (camera frame, mm)."""
    b = model.bounds
    bottom_centre = np.array([(b[0, 0] + b[1, 0]) / 2, (b[0, 1] + b[1, 1]) / 2, b[0, 2]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = bottom_at - R @ bottom_centre
    return T


def _bin_sized(along_x: float, along_y: float, cfg: DetectConfig) -> bool:
    """Whether a region whose extent is ``along_x`` x the bin's length and ``along_y`` x
    its width (under one heading) can be the bin: no longer than the bin (with
    :attr:`DetectConfig.max_extent`), the whole of one side in view (at least
    :attr:`DetectConfig.whole_side`) and at least :attr:`DetectConfig.min_extent` of the
    other. A box of clutter, a wall or the floor beside the bin is not a start."""
    if max(along_x, along_y) > cfg.max_extent:
        return False
    whole = max(along_x, along_y) >= cfg.whole_side
    return whole and min(along_x, along_y) >= cfg.min_extent


def _region_poses(
    points: np.ndarray, plane: Plane, model: BinModel, R_network: np.ndarray, cfg: DetectConfig
) -> list[np.ndarray]:
    """The hypotheses (4, 4) of one region's (N, 3) points standing on ``plane``."""
    import cv2

    length, width, _ = (float(v) for v in model.extent_mm)
    n = plane.normal
    basis = _frame(n, np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0]))
    assert basis is not None
    origin = n * plane.offset_mm  # the plane's point nearest the camera
    pts = points - origin
    uv = np.stack([pts @ basis[:, 0], pts @ basis[:, 1]], axis=1).astype(np.float32)
    _, _, angle = cv2.minAreaRect(uv)
    a = math.radians(angle)
    headings = [
        math.cos(a) * basis[:, 0] + math.sin(a) * basis[:, 1],  # the rectangle's sides
        -math.sin(a) * basis[:, 0] + math.cos(a) * basis[:, 1],
        R_network[:, 0],  # the network's heading, levelled onto the plane
    ]
    poses = []
    for x_dir in headings:
        R = _frame(n, x_dir)
        if R is None:
            continue
        px, py = pts @ R[:, 0], pts @ R[:, 1]
        seen_x, seen_y = float(np.ptp(px)), float(np.ptp(py))
        if not _bin_sized(seen_x / length, seen_y / width, cfg):
            continue
        middle = origin + (px.max() + px.min()) / 2 * R[:, 0] + (py.max() + py.min()) / 2 * R[:, 1]
        shifts_x = [0.0] + ([-1.0, 1.0] if seen_x < 0.9 * length else [])
        shifts_y = [0.0] + ([-1.0, 1.0] if seen_y < 0.9 * width else [])
        for sx in shifts_x:
            for sy in shifts_y:
                at = (
                    middle
                    + sx * (length - seen_x) / 2 * R[:, 0]
                    + sy * (width - seen_y) / 2 * R[:, 1]
                )
                poses.append(_pose(R, at, model))
    return poses


def box_hypotheses(
    xyz: np.ndarray,
    valid: np.ndarray,
    model: BinModel,
    R_network: np.ndarray,
    cfg: DetectConfig | None = None,
) -> list[tuple[str, np.ndarray]]:
    """Poses of the bin found as a box standing on a plane of the scan (module docstring).

    Args:
        xyz: (H, W, 3) the scan's points, camera frame, mm.
        valid: (H, W) bool, True where a point was measured.
        model: the bin mesh (bin frame, mm; z out of the opening, x along the long side).
        R_network: (3, 3) the network's rotation (bin -> camera), for one more heading.
        cfg: the search's parameters.

    Returns:
        Named (4, 4) poses ``T_cam_bin`` (bin -> camera, mm), ``box<plane>.<region>/<k>``;
        empty when no plane, or nothing standing on one, is found.
    """
    cfg = cfg or DetectConfig()
    xyz = np.asarray(xyz, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool) & np.all(np.isfinite(xyz), axis=2)
    if valid.sum() < 3:
        return []
    height = float(model.extent_mm[2])
    R_network = np.asarray(R_network, dtype=np.float64)
    out: list[tuple[str, np.ndarray]] = []
    for p_idx, plane in enumerate(support_planes(xyz[valid], cfg)):
        h = np.full(valid.shape, np.nan)
        h[valid] = plane.height(xyz[valid])
        with np.errstate(invalid="ignore"):
            standing = valid & (h > cfg.min_height_mm) & (h < height + cfg.above_margin_mm)
        for r_idx, region in enumerate(_regions(standing, cfg)):
            for k, T in enumerate(_region_poses(xyz[region], plane, model, R_network, cfg)):
                out.append((f"box{p_idx}.{r_idx}/{k}", T))
    return out
