"""Scenes around a bin, and scanner poses that look at it the way the real data does.

World frame: z up, the floor is the plane z = 0 (mm). The scene's bin stands on the floor
(or on a pallet) with a random yaw; around it stand clutter boxes and possibly a second
bin, and items lie inside it. The scene is static: the scans of a scene differ by the
scanner pose (:func:`sample_camera_pose`), as when a scanner is moved around a bin.

Scanner poses follow the reference data: the bin faces the scanner (the bin's z axis
points towards the camera, ``R_cam_bin[2, 2] = -cos(tilt)`` with the tilt up to
``max_tilt_deg``; 40 deg keeps R_zz in [-1, -0.77], inside the data's [-1, -0.5]), the bin
origin 800..1800 mm away (about 1200 mm +-20 % most of the time), random yaw about the
bin's z (the azimuth and the roll of the scanner), and the bin wholly inside the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from binpose.errors import BinposeError

from .bins import BinSpec, bin_corners, make_bin_mesh, sample_bin_spec
from .meshes import TriMesh, box_mesh, look_at, make_transform, prism_mesh, rot_z
from .scanner import PinholeCamera, SceneObject

__all__ = [
    "BinScene",
    "SceneVariety",
    "build_scene",
    "floor_mesh",
    "pallet_mesh",
    "sample_camera_pose",
]

PALLET_HEIGHT_MM = 144.0


@dataclass
class BinScene:
    """A scene built around one bin.

    Attributes:
        spec: the scene's bin.
        bin_mesh: its mesh in the bin frame (what ``bin.stl`` holds), mm.
        T_world_bin: (4, 4) float64 bin -> world.
        objects: every part of the scene in the world frame, the bin first.
        full: whether the bin is full (:attr:`SceneVariety.full_prob`).
    """

    spec: BinSpec
    bin_mesh: TriMesh
    T_world_bin: np.ndarray
    objects: list[SceneObject]
    full: bool = False


def floor_mesh(half_size_mm: float = 4000.0, z_mm: float = 0.0) -> TriMesh:
    """A square floor (two triangles, normal +z) of side ``2 * half_size_mm`` at z = ``z_mm``."""
    h = float(half_size_mm)
    v = np.array([[-h, -h, z_mm], [h, -h, z_mm], [h, h, z_mm], [-h, h, z_mm]])
    return TriMesh(v, np.array([[0, 1, 2], [0, 2, 3]]))


def pallet_mesh() -> TriMesh:
    """A EUR pallet (1200 x 800 x 144 mm) centred on the origin, standing on z = 0.

    Bottom boards (0..22), nine blocks (22..122) and five top boards (122..144) with gaps
    between them, so a bin on top of it casts real shadows into the gaps.
    """
    parts = []
    for y in (-327.5, 0.0, 327.5):  # three bottom boards along x
        w = 145.0 if y else 100.0
        parts.append(box_mesh((-600, y - w / 2, 0), (600, y + w / 2, 22)))
    for x in (-527.5, 0.0, 527.5):  # 3 x 3 blocks
        for y in (-327.5, 0.0, 327.5):
            parts.append(box_mesh((x - 72.5, y - 72.5, 22), (x + 72.5, y + 72.5, 122)))
    for y, w in ((-327.5, 145.0), (-163.75, 100.0), (0.0, 145.0), (163.75, 100.0), (327.5, 145.0)):
        parts.append(box_mesh((-600, y - w / 2, 122), (600, y + w / 2, 144)))
    return TriMesh.merge(parts)


@dataclass(frozen=True)
class SceneVariety:
    """What real cells show beyond the legacy scenes, each as a probability per scene.

    All zero (the default) draws nothing extra from the generator, so scenes simulated
    before it existed reproduce exactly.

    Attributes:
        full_prob: the bin is full: a layer of items covering most of its floor up to
            50..115 % of the inner depth (some above the rim), instead of a few items.
        pad_prob: the bin stands on a pad (a slab 15..60 mm thick) instead of the floor.
        wall_prob: a wall stands 0..150 mm beside one of the bin's sides.
        dark_bin_prob: the bin is dark or shiny black (albedo 0.03..0.10: weak returns,
            many dropouts on its walls).
        fill_range: (lo, hi) the fill level of a full bin, as a share of its inner depth
            (each item's height varies around it); the default is the full bins' 50..115 %.
    """

    full_prob: float = 0.0
    pad_prob: float = 0.0
    wall_prob: float = 0.0
    dark_bin_prob: float = 0.0
    fill_range: tuple[float, float] = (0.5, 1.15)

    def __post_init__(self) -> None:
        for name in ("full_prob", "pad_prob", "wall_prob", "dark_bin_prob"):
            value = float(getattr(self, name))
            if not 0.0 <= value <= 1.0:
                raise BinposeError(f"{name} must be a probability in [0, 1], got {value}")
            object.__setattr__(self, name, value)
        lo, hi = (float(v) for v in self.fill_range)
        if not 0.0 < lo <= hi <= 2.0:
            raise BinposeError(f"fill_range must be 0 < lo <= hi <= 2, got {self.fill_range}")
        object.__setattr__(self, "fill_range", (lo, hi))

    @property
    def active(self) -> bool:
        return any((self.full_prob, self.pad_prob, self.wall_prob, self.dark_bin_prob))


def _footprint_radius(spec: BinSpec) -> float:
    return float(np.hypot(max(-spec.x_min, spec.x_max), spec.y_half))


def _place_ring(
    rng: np.random.Generator,
    radius: float,
    placed: list[tuple[np.ndarray, float]],
    inner: float,
    spread: float,
) -> np.ndarray | None:
    """A floor position (2,) for a footprint of ``radius`` that overlaps none placed."""
    for _ in range(30):
        ang = rng.uniform(0.0, 2.0 * np.pi)
        dist = inner + radius + rng.uniform(20.0, 20.0 + spread)
        c = dist * np.array([np.cos(ang), np.sin(ang)])
        if all(np.linalg.norm(c - pc) > pr + radius + 20.0 for pc, pr in placed):
            return c
    return None


def _items_in_bin(
    rng: np.random.Generator, spec: BinSpec, T_world_bin: np.ndarray
) -> list[SceneObject]:
    """Small boxes and cylinders lying on the bin's inner floor (world frame)."""
    inner_x0 = spec.x_min + spec.rim_width + spec.wall
    inner_x1 = spec.x_max - spec.rim_width - spec.wall
    inner_y = spec.y_half - spec.rim_width - spec.wall
    z_floor = spec.z_min + spec.floor
    wall_h = spec.z_max - z_floor
    out: list[SceneObject] = []
    placed: list[tuple[np.ndarray, float]] = []
    for _ in range(int(rng.integers(1, 5))):
        r = float(rng.uniform(25.0, min(90.0, inner_y * 0.6)))
        h = float(rng.uniform(20.0, max(25.0, wall_h * 0.7)))
        for _try in range(20):
            c = np.array(
                [
                    rng.uniform(inner_x0 + r + 2, inner_x1 - r - 2),
                    rng.uniform(-inner_y + r + 2, inner_y - r - 2),
                ]
            )
            if all(np.linalg.norm(c - pc) > pr + r + 5 for pc, pr in placed):
                break
        else:
            continue
        placed.append((c, r))
        if rng.random() < 0.5:
            s = r / np.sqrt(2.0)
            mesh = box_mesh((-s, -s * rng.uniform(0.5, 1.0), 0.0), (s, s, h))
        else:
            mesh = prism_mesh(r, h, sides=16)
        T = T_world_bin @ make_transform(rot_z(rng.uniform(0, np.pi)), (c[0], c[1], z_floor))
        out.append(SceneObject(mesh.transformed(T), float(rng.uniform(0.15, 0.9)), "item"))
    return out


def _fill_bin(
    rng: np.random.Generator,
    spec: BinSpec,
    T_world_bin: np.ndarray,
    fill_range: tuple[float, float] = (0.5, 1.15),
) -> list[SceneObject]:
    """A full bin: a grid of boxes covering the inner floor, their tops at a level drawn
    in ``fill_range`` of the inner depth (world frame). Each cell's box is smaller than its
    cell by a random gap, turned a little, and its height varies around the level."""
    taper = spec.taper_mm
    inner_x0 = spec.x_min + spec.rim_width + spec.wall + taper
    inner_x1 = spec.x_max - spec.rim_width - spec.wall - taper
    inner_y = spec.y_half - spec.rim_width - spec.wall - taper
    z_floor = spec.z_min + spec.floor
    depth = spec.z_max - z_floor
    level = float(rng.uniform(*fill_range))
    nx, ny = int(rng.integers(2, 6)), int(rng.integers(2, 5))
    cx, cy = (inner_x1 - inner_x0) / nx, 2 * inner_y / ny
    out: list[SceneObject] = []
    for i in range(nx):
        for j in range(ny):
            if rng.random() < 0.12:  # a gap where the floor shows
                continue
            sx = cx * float(rng.uniform(0.7, 0.95)) / 2
            sy = cy * float(rng.uniform(0.7, 0.95)) / 2
            h = max(10.0, depth * level * float(rng.uniform(0.8, 1.1)))
            c = (inner_x0 + (i + 0.5) * cx, -inner_y + (j + 0.5) * cy, z_floor)
            T = T_world_bin @ make_transform(rot_z(rng.uniform(-0.12, 0.12)), c)
            box = box_mesh((-sx, -sy, 0.0), (sx, sy, h)).transformed(T)
            out.append(SceneObject(box, float(rng.uniform(0.15, 0.9)), "item"))
    return out


def _pad_under(rng: np.random.Generator, spec: BinSpec, yaw: float, pad: float) -> SceneObject:
    """A slab ``pad`` mm thick under the bin, 20..120 mm wider than it on every side."""
    margin = float(rng.uniform(20.0, 120.0))
    lo, hi = spec.bounds
    slab = box_mesh((lo[0] - margin, lo[1] - margin, 0.0), (hi[0] + margin, hi[1] + margin, pad))
    return SceneObject(
        slab.transformed(make_transform(rot_z(yaw))), float(rng.uniform(0.2, 0.6)), "pad"
    )


def _wall_beside(rng: np.random.Generator, spec: BinSpec, T_world_bin: np.ndarray) -> SceneObject:
    """A wall (3 m wide, 1.2..2 m high, 100 mm thick) 0..150 mm beside one bin side."""
    side = int(rng.integers(4))
    gap = float(rng.uniform(0.0, 150.0))
    height = float(rng.uniform(1200.0, 2000.0))
    z0 = -float(T_world_bin[2, 3])  # the floor, in the bin frame
    if side < 2:  # beyond a long side (y)
        y = spec.y_half + gap if side == 0 else -spec.y_half - gap - 100.0
        lo, hi = (-1500.0, y, z0), (1500.0, y + 100.0, z0 + height)
    else:  # beyond a short side (x)
        x = spec.x_max + gap if side == 2 else spec.x_min - gap - 100.0
        lo, hi = (x, -1500.0, z0), (x + 100.0, 1500.0, z0 + height)
    mesh = box_mesh(lo, hi).transformed(T_world_bin)
    return SceneObject(mesh, float(rng.uniform(0.2, 0.7)), "wall")


def build_scene(
    rng: np.random.Generator,
    spec: BinSpec,
    *,
    clutter: bool = True,
    pallet_prob: float = 0.3,
    second_bin_prob: float = 0.5,
    items_prob: float = 0.6,
    max_boxes: int = 4,
    dark_floor_prob: float = 0.4,
    variety: SceneVariety | None = None,
) -> BinScene:
    """A floor, the bin (on the floor or on a pallet) and, with ``clutter``, other things.

    Args:
        rng: the random generator (deterministic for a seed).
        spec: the scene's bin.
        clutter: False gives only the floor and the bin.
        pallet_prob: probability that the bin stands on a EUR pallet.
        second_bin_prob: probability of a second (random) bin beside it.
        items_prob: probability of items lying inside the bin.
        max_boxes: at most this many boxes stand around it (0..max_boxes, uniform).
        dark_floor_prob: probability of a dark floor (albedo 0.02..0.08) that returns too
            little light to be measured in most pixels.
        variety: full bins, pads, walls, dark bins (:class:`SceneVariety`); None or all
            zero: the legacy scenes, drawn exactly as before.

    Returns:
        A :class:`BinScene` in the world frame (z up, floor at z = 0, mm).
    """
    objects = []
    # a dark floor (weak returns, mostly invalid) in some scenes, as in many real scans
    dark = rng.random() < dark_floor_prob
    floor_albedo = float(rng.uniform(0.02, 0.08) if dark else rng.uniform(0.15, 0.45))
    on_pallet = clutter and rng.random() < pallet_prob
    base = PALLET_HEIGHT_MM if on_pallet else 0.0
    yaw = rng.uniform(0.0, 2.0 * np.pi)
    extra = variety if variety is not None and variety.active else None
    # the variety's draws come from a generator of their own (spawned only when there is
    # variety), so the legacy draws below stay the same
    vrng = np.random.default_rng(rng.integers(2**63)) if extra is not None else None
    pad, albedo = 0.0, spec.albedo
    if extra is not None and vrng is not None:
        if clutter and not on_pallet and vrng.random() < extra.pad_prob:
            pad = float(vrng.uniform(15.0, 60.0))
        if vrng.random() < extra.dark_bin_prob:
            albedo = float(vrng.uniform(0.03, 0.10))
    T_world_bin = make_transform(rot_z(yaw), (0.0, 0.0, base + pad - spec.z_min))
    mesh = make_bin_mesh(spec)
    objects.append(SceneObject(mesh.transformed(T_world_bin), albedo, "bin"))
    objects.append(SceneObject(floor_mesh(), floor_albedo, "floor"))
    if pad > 0 and vrng is not None:
        objects.append(_pad_under(vrng, spec, yaw, pad))
    if not clutter:
        return BinScene(spec, mesh, T_world_bin, objects)

    placed: list[tuple[np.ndarray, float]] = []
    bin_r = _footprint_radius(spec)
    if on_pallet:
        T_pal = make_transform(rot_z(yaw + rng.uniform(-0.15, 0.15)))
        objects.append(
            SceneObject(pallet_mesh().transformed(T_pal), float(rng.uniform(0.4, 0.7)), "pallet")
        )
        placed.append((np.zeros(2), max(bin_r, 721.0)))
    else:
        placed.append((np.zeros(2), bin_r))
    inner = placed[0][1]
    full = extra is not None and vrng is not None and vrng.random() < extra.full_prob
    if rng.random() < items_prob and not full:
        objects += _items_in_bin(rng, spec, T_world_bin)
    if full and vrng is not None and extra is not None:
        objects += _fill_bin(vrng, spec, T_world_bin, extra.fill_range)
    if extra is not None and vrng is not None and vrng.random() < extra.wall_prob:
        objects.append(_wall_beside(vrng, spec, T_world_bin))
    if rng.random() < second_bin_prob:
        other = sample_bin_spec(rng, None, jitter=0.1)
        r = _footprint_radius(other)
        c = _place_ring(rng, r, placed, inner, 300.0)
        if c is not None:
            placed.append((c, r))
            T = make_transform(rot_z(rng.uniform(0, 2 * np.pi)), (c[0], c[1], -other.z_min))
            objects.append(SceneObject(make_bin_mesh(other).transformed(T), other.albedo, "bin2"))
    for _ in range(int(rng.integers(0, max_boxes + 1))):
        sx, sy = rng.uniform(100.0, 450.0, size=2)
        h = float(rng.uniform(50.0, 300.0))
        r = float(np.hypot(sx, sy) / 2)
        c = _place_ring(rng, r, placed, inner, 500.0)
        if c is None:
            continue
        placed.append((c, r))
        T = make_transform(rot_z(rng.uniform(0, np.pi)), (c[0], c[1], 0.0))
        box = box_mesh((-sx / 2, -sy / 2, 0.0), (sx / 2, sy / 2, h)).transformed(T)
        objects.append(SceneObject(box, float(rng.uniform(0.15, 0.85)), "box"))
    return BinScene(spec, mesh, T_world_bin, objects, full=full)


def sample_camera_pose(
    rng: np.random.Generator,
    scene: BinScene,
    camera: PinholeCamera,
    *,
    distance_mm: tuple[float, float] = (800.0, 1800.0),
    max_tilt_deg: float = 40.0,
    margin: float = 0.02,
    max_tries: int = 500,
) -> np.ndarray:
    """A scanner pose looking at the scene's bin like the scanner of the reference data.

    Args:
        rng: the random generator.
        scene: the scene (its bin pose and size).
        camera: the intrinsics (the bin must project inside the image).
        distance_mm: allowed range of the bin origin's distance from the camera, mm;
            distances are drawn around 1200 mm +-20 % and clipped to this range.
        max_tilt_deg: the largest angle between the bin's z axis and the direction to the
            camera, degrees (R_zz = -cos(tilt)).
        margin: the bin's bounding box must lie this share of the image size inside it.
        max_tries: rejection-sampling budget.

    Returns:
        (4, 4) float64 ``T_cam_world``.
    """
    lo_d, hi_d = distance_mm
    if not 0 < lo_d < hi_d:
        raise ValueError(f"distance_mm must be (lo, hi) with 0 < lo < hi, got {distance_mm}")
    if not 0 <= max_tilt_deg < 60:
        raise ValueError(f"max_tilt_deg must be in [0, 60) (R_zz <= -0.5), got {max_tilt_deg}")
    corners = bin_corners(scene.spec)
    lo_b, hi_b = scene.spec.bounds
    size = hi_b - lo_b
    centre = (lo_b + hi_b) / 2
    for _ in range(max_tries):
        tilt = np.radians(max_tilt_deg) * np.sqrt(rng.random())  # denser at larger tilts
        az = rng.uniform(0.0, 2.0 * np.pi)
        roll = rng.uniform(0.0, 2.0 * np.pi)
        dist = float(np.clip(rng.normal(1200.0, 240.0), lo_d, hi_d))
        target = centre + np.array(
            [rng.uniform(-0.15, 0.15) * size[0], rng.uniform(-0.15, 0.15) * size[1], 0.0]
        )
        view = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
        T_bin_cam = look_at(target + dist * view, target, roll)
        T_cam_bin = np.linalg.inv(T_bin_cam)
        t_norm = float(np.linalg.norm(T_cam_bin[:3, 3]))
        if not lo_d <= t_norm <= hi_d:
            continue
        pc = corners @ T_cam_bin[:3, :3].T + T_cam_bin[:3, 3]
        if np.any(pc[:, 2] <= 1.0):
            continue
        uv = camera.project(pc)
        mu, mv = margin * camera.width, margin * camera.height
        if (
            uv[:, 0].min() >= mu
            and uv[:, 0].max() <= camera.width - 1 - mu
            and uv[:, 1].min() >= mv
            and uv[:, 1].max() <= camera.height - 1 - mv
        ):
            return T_cam_bin @ np.linalg.inv(scene.T_world_bin)
    raise BinposeError(
        f"no scanner pose within {distance_mm} mm shows the whole {scene.spec.name} bin "
        f"in a {camera.width}x{camera.height} image after {max_tries} tries"
    )
