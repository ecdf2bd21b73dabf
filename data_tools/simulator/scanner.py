"""A structured-light scanner (PhoXi-class) simulated by ray casting.

What is modelled, per pixel, in this order:

1. **Camera ray cast** (pinhole, OpenCV axes: x right, y down, z forward) against the
   scene with open3d's ``RaycastingScene`` (Embree BVH; millions of rays per second on a
   CPU core, far beyond what numpy could do). The ray direction has z = 1, so the hit
   distance ``t`` *is* the depth Z in mm.
2. **Projector visibility**: the projector sits ``baseline_mm`` beside the camera along
   camera x, toed in towards the camera's optical axis at ``projector_converge_mm``. A
   surface point is measured only if the projector lights it: the point lies in the
   projector's field of view, the surface faces the projector, and a shadow ray from the
   point (lifted 0.5 mm off the surface) to the projector is unblocked (open3d's
   ``test_occlusions``). This gives the shadows beside walls that real scans show.
3. **Dropouts**: a smooth ramp of dropout probability from ``dropout_start_deg`` to
   ``dropout_full_deg`` of incidence (the larger of the camera and projector angles),
   weak returns (dark or far surfaces) and a small rate of random speckle dropouts.
4. **Working range**: Z outside ``[z_min_mm, z_max_mm]`` is invalid.
5. **Axial noise** along the camera ray, standard deviation
   ``sigma0 + sigma_z * (Z / 1 m)^2`` grown by ``1 / cos(incidence)`` (capped).
6. **Intensity**: albedo x (ambient + Lambertian shading from the projector with a
   1/r^2 fall-off) + Gaussian noise, in [0, 1]. Camera-visible points in the projector's
   shadow keep the ambient part; pixels that hit nothing are 0.

Invalid pixels are (0, 0, 0) in the XYZ image, exactly as the real scanner writes them.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from binpose._deps import import_open3d

from .meshes import TriMesh

__all__ = [
    "REFERENCE_CAMERA",
    "PinholeCamera",
    "RayScene",
    "ScannerModel",
    "SceneObject",
    "SimulatedScan",
    "cast_camera_rays",
    "simulate_scan",
]


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole intrinsics; pixel (u, v) has its centre at integer coordinates.

    Attributes:
        width, height: image size in pixels.
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The same camera resampled to ``width`` x ``height`` pixels.

        Each axis scales on its own; the principal point maps pixel-area exactly
        (``c' = (c + 0.5) * s - 0.5``), as an area resize of the full image does.
        """
        if width < 1 or height < 1:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        sx, sy = width / self.width, height / self.height
        return PinholeCamera(
            width=int(width),
            height=int(height),
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
        )

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def ray_directions(self) -> np.ndarray:
        """(H, W, 3) float32 camera-frame ray directions with z = 1 (so t = depth in mm)."""
        u = (np.arange(self.width, dtype=np.float64) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=np.float64) - self.cy) / self.fy
        d = np.empty((self.height, self.width, 3), dtype=np.float32)
        d[..., 0] = u[None, :]
        d[..., 1] = v[:, None]
        d[..., 2] = 1.0
        return d

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points (mm, z > 0) -> (..., 2) pixel coordinates (u, v)."""
        p = np.asarray(points_cam, dtype=np.float64)
        z = p[..., 2]
        return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], -1)


REFERENCE_CAMERA = PinholeCamera(width=2064, height=1544, fx=2362.0, fy=2362.0, cx=1032.0, cy=772.0)
"""The PhoXi-class camera of the bin dataset at full resolution."""


@dataclass(frozen=True)
class ScannerModel:
    """The scanner's physics beyond the pinhole; every effect has an off switch.

    Attributes:
        baseline_mm: projector offset along camera +x, mm (0: no projector effects).
        projector_converge_mm: the projector is toed in to point at (0, 0, this) in the
            camera frame, mm.
        projector_fov_scale: the projector's field of view relative to the reference
            camera's (1: the same half-angles, about 24.4 x 18.1 deg); the default 1.15
            lights the whole image at the convergence distance, and leaves a strip on the
            image's far side (+x) dark beyond about 1.6 m, as a toed-in projector does.
        z_min_mm, z_max_mm: working range on the depth Z, mm.
        sigma0_mm: axial noise floor, mm.
        sigma_z_mm: axial noise at 1 m that grows with (Z / 1 m)^2, mm.
        max_noise_gain: cap of the 1 / cos(incidence) noise growth.
        dropout_start_deg, dropout_full_deg: incidence angles where the dropout
            probability starts to rise and reaches 1 (a smoothstep between them).
        speckle_dropout: probability of a random dropout on any surface.
        min_signal: returns about this weak (albedo x shading, in [0, 1]) are invalid
            half the time (a smooth ramp from 0.5x to 2x it); the ideal scanner cuts at it.
        reference_distance_mm: projector distance where the shading's 1/r^2 fall-off is 1.
        ambient: share of intensity not coming from the projector.
        intensity_noise: standard deviation of the additive intensity noise.
        noise: False turns off all randomness (noise and random dropouts): an ideal scanner
            whose points lie exactly on the surfaces.
    """

    baseline_mm: float = 350.0
    projector_converge_mm: float = 1200.0
    projector_fov_scale: float = 1.15
    z_min_mm: float = 458.0
    z_max_mm: float = 2118.0
    sigma0_mm: float = 0.1
    sigma_z_mm: float = 0.2
    max_noise_gain: float = 4.0
    dropout_start_deg: float = 70.0
    dropout_full_deg: float = 86.0
    speckle_dropout: float = 0.002
    min_signal: float = 0.04
    reference_distance_mm: float = 1100.0
    ambient: float = 0.08
    intensity_noise: float = 0.01
    noise: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.z_min_mm < self.z_max_mm:
            raise ValueError(f"need 0 < z_min < z_max, got {self.z_min_mm}, {self.z_max_mm}")
        if not 0 <= self.dropout_start_deg < self.dropout_full_deg <= 90:
            raise ValueError("need 0 <= dropout_start_deg < dropout_full_deg <= 90")

    def with_noise_scale(self, scale: float) -> ScannerModel:
        """This scanner with its random errors (axial noise floor and growth, speckle
        dropouts, intensity noise) multiplied by ``scale`` (>= 0; 1 returns an equal model).

        Used to simulate a noisier or cleaner scanner than the one a model was trained on
        (the held-out root of the training recipe is simulated at 1.5x).
        """
        import dataclasses

        scale = float(scale)
        if not (scale >= 0.0 and np.isfinite(scale)):
            raise ValueError(f"noise scale must be a finite number >= 0, got {scale}")
        return dataclasses.replace(
            self,
            sigma0_mm=self.sigma0_mm * scale,
            sigma_z_mm=self.sigma_z_mm * scale,
            speckle_dropout=min(1.0, self.speckle_dropout * scale),
            intensity_noise=self.intensity_noise * scale,
        )

    @classmethod
    def ideal(cls, baseline_mm: float = 350.0) -> ScannerModel:
        """No noise, no dropouts, no signal threshold: only geometry (projector shadows and
        working range) decides validity. For tests that compute the expected result."""
        return cls(
            baseline_mm=baseline_mm,
            noise=False,
            dropout_start_deg=89.0,
            dropout_full_deg=90.0,
            speckle_dropout=0.0,
            min_signal=0.0,
            intensity_noise=0.0,
        )


@dataclass(frozen=True)
class SceneObject:
    """One rigid part of a scene.

    Attributes:
        mesh: the triangles, in the scene's world frame, mm.
        albedo: diffuse reflectance in [0, 1].
        label: a short name ("bin", "floor", "pallet", "box", "item", "bin2", ...).
    """

    mesh: TriMesh
    albedo: float
    label: str


class RayScene:
    """A static scene prepared for ray casting; build once, cast many scans.

    Args:
        objects: the parts of the scene, in one world frame (mm).
    """

    def __init__(self, objects: Sequence[SceneObject]) -> None:
        if not objects:
            raise ValueError("a scene needs at least one object")
        o3d = import_open3d()
        self._o3c = o3d.core
        self.objects = tuple(objects)
        self._scene = o3d.t.geometry.RaycastingScene()
        normals: list[np.ndarray] = []
        albedo: list[float] = []
        offsets = [0]
        for obj in self.objects:
            gid = self._scene.add_triangles(
                o3d.core.Tensor(obj.mesh.vertices.astype(np.float32)),
                o3d.core.Tensor(obj.mesh.triangles.astype(np.uint32)),
            )
            if gid != len(normals):  # ids are assigned 0, 1, 2, ... in order
                raise RuntimeError(f"unexpected open3d geometry id {gid}")
            normals.append(obj.mesh.face_normals().astype(np.float32))
            offsets.append(offsets[-1] + len(obj.mesh.triangles))
            albedo.append(obj.albedo)
        # one table of all face normals: geometry g's triangle p is row offsets[g] + p
        self._normals = np.ascontiguousarray(np.concatenate(normals).T)  # (3, T)
        self._offsets = np.asarray(offsets[:-1], dtype=np.int64)
        self.albedo = np.asarray(albedo, dtype=np.float32)
        self.labels = tuple(obj.label for obj in self.objects)

    def cast(self, rays: np.ndarray) -> dict[str, np.ndarray]:
        """Cast rays (N, 6) float32 ``[origin, direction]`` (world frame, mm).

        Returns:
            ``t_hit`` (N,) float32 in units of the direction's length (inf: miss),
            ``geometry_ids`` and ``primitive_ids`` (N,) int64 (-1: miss).
        """
        rays = np.ascontiguousarray(rays, dtype=np.float32)
        ans = self._scene.cast_rays(self._o3c.Tensor.from_numpy(rays))
        t = ans["t_hit"].numpy()
        miss = ~np.isfinite(t)
        gid = ans["geometry_ids"].numpy().astype(np.int64)
        pid = ans["primitive_ids"].numpy().astype(np.int64)
        gid[miss] = -1
        pid[miss] = -1
        return {"t_hit": t, "geometry_ids": gid, "primitive_ids": pid}

    def occluded(self, rays: np.ndarray) -> np.ndarray:
        """(N,) bool: whether anything lies on each segment ``origin + s * direction``,
        s in (0, 1), for rays (N, 6) float32 ``[origin, direction]`` (world frame, mm)."""
        rays = np.ascontiguousarray(rays, dtype=np.float32)
        ans = self._scene.test_occlusions(self._o3c.Tensor.from_numpy(rays), tnear=0.0, tfar=1.0)
        return ans.numpy().astype(bool)

    def face_normals(self, geometry_ids: np.ndarray, primitive_ids: np.ndarray) -> np.ndarray:
        """(3, N) float32 outward world-frame normals of the hit triangles (all ids >= 0),
        one column per ray (structure-of-arrays, see :func:`simulate_scan`)."""
        return self._normals[:, self._offsets[geometry_ids] + primitive_ids]


@dataclass
class SimulatedScan:
    """One simulated scan, in the camera frame.

    Attributes:
        xyz: (H, W, 3) float32 measured points, camera frame, mm; invalid pixels (0, 0, 0).
        valid: (H, W) bool, the pixels with a measurement.
        intensity: (H, W) float32 gray scale in [0, 1].
        labels: (H, W) int16 index of the scene object the camera ray hit (-1: nothing).
        camera_hit: (H, W) bool, the camera ray hit a surface within the working range.
        projector_lit: (H, W) bool, the hit point is lit by the projector.
        depth_true: (H, W) float32 noise-free depth Z of the camera ray's hit, mm (inf: miss).
        T_cam_world: (4, 4) float64 world -> camera.
    """

    xyz: np.ndarray
    valid: np.ndarray
    intensity: np.ndarray
    labels: np.ndarray
    camera_hit: np.ndarray
    projector_lit: np.ndarray
    depth_true: np.ndarray
    T_cam_world: np.ndarray = field(repr=False)


@functools.lru_cache(maxsize=8)
def _ray_directions(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """(3, H*W) float32 camera-frame directions (z = 1) and (H*W,) their inverse lengths."""
    d = np.ascontiguousarray(camera.ray_directions().reshape(-1, 3).T)
    inv_len = (1.0 / np.sqrt(np.einsum("ij,ij->j", d, d))).astype(np.float32)
    d.setflags(write=False)
    inv_len.setflags(write=False)
    return d, inv_len


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise dot products of two (3, N) arrays -> (N,)."""
    return np.einsum("ij,ij->j", a, b)


def _cast(
    scene: RayScene, T_world_cam: np.ndarray, camera: PinholeCamera
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Camera rays: ``(t_hit, geometry_ids, primitive_ids, D_cam (3, N), inv_len (N,))``."""
    d_cam, inv_len = _ray_directions(camera)
    rays = np.empty((d_cam.shape[1], 6), dtype=np.float32)
    rays[:, :3] = T_world_cam[:3, 3]
    rays[:, 3:] = (T_world_cam[:3, :3].astype(np.float32) @ d_cam).T
    ans = scene.cast(rays)
    return ans["t_hit"], ans["geometry_ids"], ans["primitive_ids"], d_cam, inv_len


def cast_camera_rays(
    scene: RayScene, T_cam_world: np.ndarray, camera: PinholeCamera
) -> dict[str, np.ndarray]:
    """The bare camera ray cast (no scanner physics): the benchmark's baseline.

    Args:
        scene: the prepared scene (world frame, mm).
        T_cam_world: (4, 4) world -> camera transform (mm).
        camera: the intrinsics.

    Returns:
        ``t_hit`` (H*W,) float32 depth Z in mm (inf: miss); ``geometry_ids`` and
        ``primitive_ids`` (H*W,) int64 (-1: miss); pixels in row-major order.
    """
    T_world_cam = np.linalg.inv(np.asarray(T_cam_world, dtype=np.float64))
    t, gid, pid, _, _ = _cast(scene, T_world_cam, camera)
    return {"t_hit": t, "geometry_ids": gid, "primitive_ids": pid}


def _smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """0 below ``lo``, 1 above ``hi``, a smooth cubic between (a step when lo == hi)."""
    if hi <= lo:
        return (x >= hi).astype(np.float32)
    s = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _projector_axes(baseline_mm: float, converge_mm: float) -> np.ndarray:
    """(3, 3) rows: the projector's x, y, z axes in the camera frame (toed in towards the
    point (0, 0, converge_mm) on the camera's optical axis)."""
    z = np.array([-baseline_mm, 0.0, converge_mm])
    z /= np.linalg.norm(z)
    x = np.array([z[2], 0.0, -z[0]])
    return np.stack([x, np.array([0.0, 1.0, 0.0]), z])


@dataclass
class _Hits:
    """The camera rays of one scan, and those that hit within the working range.

    Vectors are (3, N) arrays (structure of arrays): rotations are (3, 3) x (3, N) BLAS
    products and gathers stay contiguous, several times faster than (N, 3) in numpy.

    Attributes:
        t_hit: (H*W,) float32 depth Z of every camera ray's hit, mm (inf: miss).
        gid: (H*W,) geometry id of every ray's hit (-1: miss).
        d_all: (3, H*W) float32 camera-frame ray directions (z = 1).
        idx: (n,) flat pixel index of each hit in the working range.
        t: (n,) float32 its depth, mm.
        P: (3, n) float32 its point, camera frame, mm.
        N: (3, n) float32 the surface normal there, camera frame, facing the camera.
        cos_cam: (n,) cosine of the camera's incidence angle.
    """

    t_hit: np.ndarray
    gid: np.ndarray
    d_all: np.ndarray
    idx: np.ndarray
    t: np.ndarray
    P: np.ndarray
    N: np.ndarray
    cos_cam: np.ndarray


def _camera_hits(
    scene: RayScene,
    T_world_cam: np.ndarray,
    R_wc: np.ndarray,
    camera: PinholeCamera,
    scanner: ScannerModel,
) -> _Hits:
    """Step 1: the camera rays; ``t`` is the depth Z (the directions have z = 1)."""
    t_hit, gid, pid, d_all, inv_len = _cast(scene, T_world_cam, camera)
    hit = (gid >= 0) & (t_hit >= scanner.z_min_mm) & (t_hit <= scanner.z_max_mm)
    idx = np.flatnonzero(hit)
    t = t_hit[idx]
    D = d_all[:, idx]
    P = D * t  # camera frame, mm
    N = R_wc.T @ scene.face_normals(gid[idx], pid[idx])  # R_cam_world @ n_world
    cos_cam = -_dot(N, D) * inv_len[idx]
    N *= np.where(cos_cam < 0, -1.0, 1.0).astype(np.float32)  # face the camera
    cos_cam = np.abs(cos_cam)
    return _Hits(t_hit, gid, d_all, idx, t, P, N, cos_cam)


def _projector_light(
    hits: _Hits,
    scene: RayScene,
    scanner: ScannerModel,
    R_wc: np.ndarray,
    t_wc: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 2: which hits the projector lights (in its field of view, facing it, and the
    segment to it unblocked).

    Returns:
        ``(lit, r_proj, cos_proj)``: (n,) bool; the distance to the projector, mm; the
        cosine of the projector's incidence angle.
    """
    P, N = hits.P, hits.N
    proj = np.array([[scanner.baseline_mm], [0.0], [0.0]], dtype=np.float32)
    to_proj = proj - P
    r_proj = np.sqrt(_dot(to_proj, to_proj))
    cos_proj = _dot(N, to_proj) / np.maximum(r_proj, 1e-6)
    lit = cos_proj > 1e-3
    if scanner.baseline_mm > 0:
        Q = _projector_axes(scanner.baseline_mm, scanner.projector_converge_mm).astype(
            np.float32
        ) @ (P - proj)  # points in the projector frame
        tan_x = scanner.projector_fov_scale * (REFERENCE_CAMERA.width / 2) / REFERENCE_CAMERA.fx
        tan_y = scanner.projector_fov_scale * (REFERENCE_CAMERA.height / 2) / REFERENCE_CAMERA.fy
        lit &= (Q[2] > 0) & (np.abs(Q[0]) <= tan_x * Q[2]) & (np.abs(Q[1]) <= tan_y * Q[2])
        # shadow rays for every hit (the few already unlit cost less than gathering the rest)
        start = P + 0.5 * N  # lifted off the surface, camera frame
        shadow = np.empty((len(hits.idx), 6), dtype=np.float32)  # world frame rays
        shadow[:, :3] = (R_wc @ start + t_wc).T
        shadow[:, 3:] = (R_wc @ (proj - start)).T
        lit &= ~scene.occluded(shadow)
    return lit, r_proj, cos_proj


def _measure(
    hits: _Hits,
    lit: np.ndarray,
    cos_proj: np.ndarray,
    signal: np.ndarray,
    scanner: ScannerModel,
    rng: np.random.Generator | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Steps 3 to 5: dropouts (incidence, weak returns, speckle), the axial noise and the
    working range.

    Returns:
        ``(valid, depth)``: (n,) bool, the hits with a measurement; (n,) float32 measured
        depth, mm.
    """
    t, cos_cam = hits.t, hits.cos_cam
    # incidence: the larger of the camera's and the projector's angle; the dropout ramp is
    # evaluated only where it can be non-zero (most surfaces are far from grazing)
    cos_inc = np.minimum(cos_cam, cos_proj)
    p_drop = np.zeros(len(hits.idx), dtype=np.float32)
    steep = np.flatnonzero(cos_inc < np.cos(np.radians(scanner.dropout_start_deg)))
    incidence = np.degrees(np.arccos(np.clip(cos_inc[steep], 0.0, 1.0)))
    p_drop[steep] = _smoothstep(incidence, scanner.dropout_start_deg, scanner.dropout_full_deg)
    depth = t
    if scanner.noise:
        assert rng is not None
        weak = 1.0 - _smoothstep(signal, 0.5 * scanner.min_signal, 2.0 * scanner.min_signal)
        p_keep = (1.0 - p_drop) * (1.0 - weak) * (1.0 - scanner.speckle_dropout)
        valid = lit & (rng.random(len(hits.idx), dtype=np.float32) < p_keep)
        # 5. axial noise along the camera ray
        gain = np.minimum(1.0 / np.maximum(cos_cam, 1e-3), scanner.max_noise_gain)
        sigma = (scanner.sigma0_mm + scanner.sigma_z_mm * (t * 1e-3) ** 2) * gain
        noise = rng.standard_normal(len(hits.idx), dtype=np.float32)
        depth = t + noise * sigma.astype(np.float32)
    else:
        valid = lit & (signal >= scanner.min_signal) & (p_drop < 1.0)
    valid &= (depth >= scanner.z_min_mm) & (depth <= scanner.z_max_mm)
    return valid, depth


def _to_images(
    hits: _Hits,
    lit: np.ndarray,
    valid: np.ndarray,
    depth: np.ndarray,
    intensity_of_hits: np.ndarray,
    camera: PinholeCamera,
    T_cam_world: np.ndarray,
) -> SimulatedScan:
    """The per-hit results written into (H, W) images."""
    H, W = camera.height, camera.width
    n_pix = H * W
    idx, gid = hits.idx, hits.gid
    vi = idx[valid]
    depth_img = np.zeros(n_pix, dtype=np.float32)
    depth_img[vi] = depth[valid]
    xyz = np.empty((n_pix, 3), dtype=np.float32)
    for k in range(3):  # zeros where invalid: the direction times depth 0 ...
        np.multiply(hits.d_all[k], depth_img, out=xyz[:, k])
    xyz += 0.0  # ... and -0.0 (negative direction x 0) made +0.0, as the scanner writes
    intensity = np.zeros(n_pix, dtype=np.float32)
    intensity[idx] = np.clip(intensity_of_hits, 0.0, 1.0)
    labels = np.where(gid >= 0, gid, -1).astype(np.int16)
    camera_hit = np.zeros(n_pix, dtype=bool)
    camera_hit[idx] = True
    projector_lit = np.zeros(n_pix, dtype=bool)
    projector_lit[idx[lit]] = True
    valid_img = np.zeros(n_pix, dtype=bool)
    valid_img[vi] = True
    return SimulatedScan(
        xyz=xyz.reshape(H, W, 3),
        valid=valid_img.reshape(H, W),
        intensity=intensity.reshape(H, W),
        labels=labels.reshape(H, W),
        camera_hit=camera_hit.reshape(H, W),
        projector_lit=projector_lit.reshape(H, W),
        depth_true=np.where(gid >= 0, hits.t_hit, np.inf).astype(np.float32).reshape(H, W),
        T_cam_world=T_cam_world,
    )


def simulate_scan(
    scene: RayScene,
    T_cam_world: np.ndarray,
    camera: PinholeCamera,
    scanner: ScannerModel | None = None,
    rng: np.random.Generator | None = None,
) -> SimulatedScan:
    """Simulate one scan of ``scene`` from the camera pose ``T_cam_world``.

    The steps of the module docstring: :func:`_camera_hits` (1), :func:`_projector_light`
    (2), the signal, :func:`_measure` (3 to 5), the intensity (6), :func:`_to_images`.

    Args:
        scene: the prepared scene (world frame, mm).
        T_cam_world: (4, 4) float64 world -> camera transform (mm); camera axes as OpenCV.
        camera: the intrinsics (image size and focal lengths).
        scanner: the physics; default :class:`ScannerModel` ().
        rng: random generator for noise and dropouts; required unless ``scanner.noise`` is
            False (then unused).

    Returns:
        A :class:`SimulatedScan`; deterministic for the same inputs and generator state.
    """
    scanner = scanner or ScannerModel()
    T_cam_world = np.asarray(T_cam_world, dtype=np.float64)
    if T_cam_world.shape != (4, 4):
        raise ValueError(f"T_cam_world must be (4, 4), got {T_cam_world.shape}")
    if scanner.noise and rng is None:
        raise ValueError("simulate_scan needs an rng when scanner.noise is True")
    T_world_cam = np.linalg.inv(T_cam_world)
    R_wc = T_world_cam[:3, :3].astype(np.float32)
    t_wc = T_world_cam[:3, 3].astype(np.float32)[:, None]

    hits = _camera_hits(scene, T_world_cam, R_wc, camera, scanner)
    lit, r_proj, cos_proj = _projector_light(hits, scene, scanner, R_wc, t_wc)
    # 3. the signal the projector returns
    albedo = scene.albedo[hits.gid[hits.idx]]
    falloff = (scanner.reference_distance_mm / np.maximum(r_proj, 1.0)) ** 2
    shading = np.where(lit, np.clip(cos_proj, 0.0, 1.0) * falloff, 0.0).astype(np.float32)
    valid, depth = _measure(hits, lit, cos_proj, albedo * shading, scanner, rng)
    # 6. intensity (its noise drawn after the dropouts' and the depth's)
    inten = albedo * (scanner.ambient + (1.0 - scanner.ambient) * shading)
    if scanner.noise and scanner.intensity_noise > 0:
        assert rng is not None
        n = len(hits.idx)
        inten = inten + rng.standard_normal(n, dtype=np.float32) * scanner.intensity_noise
    return _to_images(hits, lit, valid, depth, inten, camera, T_cam_world)
