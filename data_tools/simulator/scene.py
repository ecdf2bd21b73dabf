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

__all__ = ["BinScene", "build_scene", "floor_mesh", "pallet_mesh", "sample_camera_pose"]

PALLET_HEIGHT_MM = 144.0


@dataclass
class BinScene:
    """A scene built around one bin.

    Attributes:
        spec: the scene's bin.
        bin_mesh: its mesh in the bin frame (what ``bin.stl`` holds), mm.
        T_world_bin: (4, 4) float64 bin -> world.
        objects: every part of the scene in the world frame, the bin first.
    """

    spec: BinSpec
    bin_mesh: TriMesh
    T_world_bin: np.ndarray
    objects: list[SceneObject]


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
    T_world_bin = make_transform(rot_z(yaw), (0.0, 0.0, base - spec.z_min))
    mesh = make_bin_mesh(spec)
    objects.append(SceneObject(mesh.transformed(T_world_bin), spec.albedo, "bin"))
    objects.append(SceneObject(floor_mesh(), floor_albedo, "floor"))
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
    if rng.random() < items_prob:
        objects += _items_in_bin(rng, spec, T_world_bin)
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
    return BinScene(spec, mesh, T_world_bin, objects)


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
