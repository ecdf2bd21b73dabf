"""CPU renderer of the benchmark scene: open3d ray casting plus Lambert shading.

The scene of the reference (``cube-benchmark.md``): the camera at (0, -15, 0) looking
along +y with +z up and Blender's default lens (50 mm on a 36 mm sensor, horizontal field
of view 2·atan(18/50) ≈ 39.6°), one point light at (5, -10, 5), a neutral uniform
background. The object is turned by R about the origin (world point = R · object point).

Speed: the ray-casting scene (open3d's Embree BVH) is built ONCE for the object in its
own frame. Rotating the object by R is the same as rotating the camera (and the light) by
Rᵀ, so each image casts the fixed camera rays turned into the object frame and shades
there; no per-image scene rebuild. :func:`render_rebuild` is the slow, obviously right
twin (rotate the vertices, build a scene, shade in the world frame); the tests check that
both give the same image and the benchmark measures the ratio.

Shading, in linear light: albedo · (ambient + strength · max(0, n·l) · visible · d0²/d²)
with the light's inverse-square falloff normalised so that the irradiance equals
``strength`` at the light's distance d0 from the origin, hard shadows from a second
(occlusion) ray per lit surface point, then sRGB encoding to 8 bits. Optional
supersampling (``antialias=k``: k×k rays per pixel, box filter) smooths the edges.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from binpose._deps import import_open3d
from synthetic.geometry import BOXES, object_mesh
from synthetic.textures import (
    Texture,
    bake_texture,
    make_texture,
    srgb_to_linear,
)

__all__ = ["CameraSpec", "CubeRenderer", "LightSpec", "render_rebuild"]

#: Blender's default camera: 50 mm focal length on a 36 mm wide sensor.
BLENDER_HFOV_DEG = float(np.degrees(2.0 * np.arctan(18.0 / 50.0)))


@dataclass(frozen=True)
class CameraSpec:
    """Pinhole camera in the world frame (object units).

    Attributes:
        position: (3,) camera centre.
        forward: (3,) viewing direction.
        up: (3,) image up direction (orthogonalised against ``forward``).
        fov_deg: field of view across the larger image side, degrees (Blender's sensor
            fit "auto").
    """

    position: tuple[float, float, float] = (0.0, -15.0, 0.0)
    forward: tuple[float, float, float] = (0.0, 1.0, 0.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = BLENDER_HFOV_DEG

    def ray_directions(self, width: int, height: int, antialias: int = 1) -> np.ndarray:
        """World-frame ray directions through the pixel (sub-pixel) centres.

        Args:
            width: image width in pixels.
            height: image height in pixels.
            antialias: k, giving k×k regularly spaced rays per pixel.

        Returns:
            (height·k, width·k, 3) float64 directions (not normalised; the forward
            component is 1), row 0 at the top of the image.
        """
        f = np.asarray(self.forward, float)
        f = f / np.linalg.norm(f)
        up = np.asarray(self.up, float)
        up = up - (up @ f) * f
        up = up / np.linalg.norm(up)
        right = np.cross(f, up)
        w, h = width * antialias, height * antialias
        focal = 0.5 * max(w, h) / np.tan(np.radians(self.fov_deg) / 2.0)
        x = (np.arange(w) + 0.5 - w / 2.0) / focal
        y = (np.arange(h) + 0.5 - h / 2.0) / focal
        xx, yy = np.meshgrid(x, y)
        return f + xx[..., None] * right - yy[..., None] * up


@dataclass(frozen=True)
class LightSpec:
    """Point light and the shading constants (linear light).

    Attributes:
        position: (3,) light position in the world frame (object units).
        strength: irradiance factor at the light's distance from the origin.
        ambient: constant ambient term added to the direct light.
        background_srgb: the uniform background colour (sRGB, [0, 1]).
        shadows: cast occlusion rays towards the light.
    """

    position: tuple[float, float, float] = (5.0, -10.0, 5.0)
    strength: float = 1.0
    ambient: float = 0.22
    background_srgb: tuple[float, float, float] = (0.42, 0.42, 0.42)
    shadows: bool = True


def _linear_to_srgb8(c: np.ndarray) -> np.ndarray:
    """Linear RGB (...) float -> sRGB uint8 (...)."""
    c = np.clip(c, 0.0, 1.0)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def _downsample(img: np.ndarray, k: int) -> np.ndarray:
    """(H·k, W·k, 3) -> (H, W, 3) by averaging k×k blocks."""
    if k == 1:
        return img
    h, w = img.shape[0] // k, img.shape[1] // k
    return img.reshape(h, k, w, k, 3).mean(axis=(1, 3))


def _build_scene(vertices: np.ndarray, triangles: np.ndarray):  # -> o3d RaycastingScene

    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(triangles, dtype=np.uint32)),
    )
    return scene


def _shade(
    scene,
    origin: np.ndarray,
    dirs: np.ndarray,
    light_pos: np.ndarray,
    normals_by_triangle: np.ndarray,
    albedo_fn,
    light: LightSpec,
    light_d0_sq: float,
    nthreads: int,
) -> np.ndarray:
    """Cast primary rays and shade them, all in one frame (the scene's).

    Args:
        scene: the open3d ray-casting scene in this frame.
        origin: (3,) camera centre in this frame.
        dirs: (H, W, 3) ray directions in this frame.
        light_pos: (3,) light position in this frame.
        normals_by_triangle: (T, 3) outward normals in this frame.
        albedo_fn: ((N, 3) hit points in this frame, (N,) triangle ids) -> (N, 3) linear
            albedo.
        light: shading constants.
        light_d0_sq: squared distance light-origin (falloff normalisation).
        nthreads: open3d threads (0 = all cores).

    Returns:
        (H, W, 3) float32 linear RGB.
    """

    o3d = import_open3d()
    h, w = dirs.shape[:2]
    rays = np.empty((h * w, 6), dtype=np.float32)
    rays[:, :3] = origin
    rays[:, 3:] = dirs.reshape(-1, 3)
    ans = scene.cast_rays(o3d.core.Tensor(rays), nthreads=nthreads)
    t = ans["t_hit"].numpy()
    hit = np.isfinite(t)
    out = np.empty((h * w, 3), dtype=np.float32)
    out[:] = srgb_to_linear(np.asarray(light.background_srgb)).astype(np.float32)
    if not hit.any():
        return out.reshape(h, w, 3)
    prim = ans["primitive_ids"].numpy()[hit].astype(np.int64)
    p = rays[hit, :3] + t[hit, None] * rays[hit, 3:]
    n = normals_by_triangle[prim].astype(np.float32)
    to_light = light_pos.astype(np.float32) - p
    d2 = (to_light * to_light).sum(1)
    ndotl = np.maximum((n * to_light).sum(1) / np.sqrt(d2), 0.0)
    direct = light.strength * ndotl * (light_d0_sq / d2)
    if light.shadows:
        lit = ndotl > 0
        if lit.any():
            srays = np.empty((int(lit.sum()), 6), dtype=np.float32)
            srays[:, :3] = p[lit] + 1e-3 * n[lit]
            srays[:, 3:] = to_light[lit]  # t in [0, 1) reaches the light
            occluded = scene.test_occlusions(
                o3d.core.Tensor(srays), tnear=0.0, tfar=1.0, nthreads=nthreads
            ).numpy()
            direct[np.flatnonzero(lit)[occluded]] = 0.0
    out[hit] = albedo_fn(p, prim) * (light.ambient + direct)[:, None]
    return out.reshape(h, w, 3)


@dataclass
class CubeRenderer:
    """Renders the benchmark object under a rotation; the ray-casting scene is built once.

    Attributes:
        texture: texture style (``voronoi``, ``strong``, ``monochrome``) or a
            :class:`~synthetic.textures.Texture`.
        width: image width in pixels.
        height: image height in pixels (defaults to ``width``).
        antialias: k×k rays per pixel (1 = one ray through each pixel centre).
        texture_seed: seed of the Voronoi texture (fixed: the same object every run).
        palette: the texture's colours, ``"reference"`` (the reference's) or
            ``"random-hue"`` (binpose's first); see :mod:`synthetic.textures`. Taken from
            the texture when ``texture`` is a :class:`~synthetic.textures.Texture`.
        texels_per_unit: resolution of the baked texture (see
            :class:`~synthetic.textures.BakedTexture`); ``None`` picks 0.25 texels per
            object unit per ray across the image width (a ray's footprint at the object
            is about 10.8 / width object units, so a texel is about 0.4 of it).
        texture_lookup: ``"baked"`` (gather from the baked texel grid) or ``"exact"``
            (nearest seed per hit point, a KD-tree query; slower, for comparison).
        camera: the camera.
        light: the light and shading constants.
        nthreads: open3d ray-casting threads (0 = all cores).

    Example:
        >>> r = CubeRenderer("voronoi", 64)
        >>> r.render(np.eye(3)).shape
        (64, 64, 3)
    """

    texture: str | Texture = "voronoi"
    width: int = 256
    height: int | None = None
    antialias: int = 1
    texture_seed: int = 0
    palette: str = "reference"
    texels_per_unit: float | None = None
    texture_lookup: str = "baked"
    camera: CameraSpec = field(default_factory=CameraSpec)
    light: LightSpec = field(default_factory=LightSpec)
    nthreads: int = 0

    def __post_init__(self) -> None:
        if self.height is None:
            self.height = self.width
        if self.width < 1 or self.height < 1:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if self.texture_lookup not in ("baked", "exact"):
            raise ValueError(
                f"texture_lookup must be 'baked' or 'exact', got {self.texture_lookup!r}"
            )
        if self.antialias < 1:
            raise ValueError(f"antialias must be at least 1, got {self.antialias}")
        self.mesh = object_mesh(BOXES)
        texture = self.texture
        if isinstance(texture, str):
            texture = make_texture(texture, self.mesh, seed=self.texture_seed, palette=self.palette)
        self.texture = texture
        self.palette = texture.palette
        if self.texels_per_unit is None:
            self.texels_per_unit = float(max(16, int(np.ceil(0.25 * self.width * self.antialias))))
        self.baked = bake_texture(texture, self.mesh, self.texels_per_unit)
        self._scene = _build_scene(self.mesh.vertices, self.mesh.triangles)
        dirs = self.camera.ray_directions(self.width, self.height, self.antialias)
        self._dirs = dirs.astype(np.float32)
        self._cam = np.asarray(self.camera.position, float)
        self._light = np.asarray(self.light.position, float)
        self._d0_sq = float(self._light @ self._light)
        self._albedo: Callable[[np.ndarray, np.ndarray], np.ndarray]
        if self.texture_lookup == "baked":
            self._albedo = self.baked.albedo
        else:
            self._albedo = lambda p, _tri: texture.albedo(p)

    def render_linear(self, R: np.ndarray) -> np.ndarray:
        """Render in linear light.

        Args:
            R: (3, 3) rotation of the object (object -> world), float.

        Returns:
            (height, width, 3) float32 linear RGB.
        """
        R = _check_rotation(R)
        # A world vector v is Rᵀ v in the object frame; for row vectors, v @ R.
        img = _shade(
            self._scene,
            self._cam @ R,
            self._dirs @ R.astype(np.float32),
            self._light @ R,
            self.mesh.normals,
            self._albedo,
            self.light,
            self._d0_sq,
            self.nthreads,
        )
        return _downsample(img, self.antialias)

    def render(self, R: np.ndarray) -> np.ndarray:
        """Render one image.

        Args:
            R: (3, 3) rotation of the object (object -> world), float.

        Returns:
            (height, width, 3) uint8 sRGB image, RGB order.
        """
        return _linear_to_srgb8(self.render_linear(R))


def render_rebuild(renderer: CubeRenderer, R: np.ndarray) -> np.ndarray:
    """The baseline: rotate the vertices, rebuild the ray-casting scene, shade in the world.

    Gives the same image as ``renderer.render(R)`` (up to float rounding) but builds a new
    open3d scene per image; the benchmark's reference point.

    Args:
        renderer: supplies mesh, texture, camera, light and image size.
        R: (3, 3) rotation of the object (object -> world).

    Returns:
        (height, width, 3) uint8 sRGB image.
    """
    R = _check_rotation(R)
    mesh = renderer.mesh
    scene = _build_scene(mesh.vertices @ R.T, mesh.triangles)
    img = _shade(
        scene,
        renderer._cam,
        renderer._dirs,
        renderer._light,
        mesh.normals @ R.T,
        lambda p_world, prim: renderer._albedo(p_world @ R.astype(np.float32), prim),
        renderer.light,
        renderer._d0_sq,
        renderer.nthreads,
    )
    return _linear_to_srgb8(_downsample(img, renderer.antialias))


def _check_rotation(R: np.ndarray) -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"R must be a (3, 3) rotation matrix, got shape {R.shape}")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise ValueError(f"R is not a proper rotation matrix (RᵀR ≠ I or det < 0):\n{R}")
    return R
