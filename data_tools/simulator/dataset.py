"""Simulate whole dataset roots in the bin dataset's format.

A root holds one folder per scene (``sim000_grey_box``, ...), each with ``bin.stl`` (the
scene's bin, mm, bin frame) and ``scans_per_scene`` scans written by
:func:`binpose.scans.write_scan`, so the files are exactly what the reader expects:

- **real-like scenes**: ``scan_NNN_positions.exr``, ``scan_NNN_intensitymap.png`` and the
  annotation ``scan_NNN.txt`` with the transform and the 8 corners of the bin model's
  bounding box in the camera frame;
- **synthetic-like scenes**: the ``synthetic`` flag file, ``scan_NNN_colors.png`` (a
  tinted rendering) instead of the intensity map, and annotations without corners.

Among the real-like scans, a share is written **left-handed** (the bin's y column
negated, det = -1, as 157 of the 481 real training scans are; the reader's det fix
restores the true pose) and a share as **failed annotations** ``scan_NNN_bad.txt`` (the
transform deliberately off by 15..40 deg and 20..60 mm, corners consistent with it), which
discovery must skip. Which scans get which is drawn once per dataset with exact counts
(``round(share * real scans)``), so a test can count them.

Randomness: one ``numpy.random.SeedSequence(seed)``; child 0 draws the plan (which scenes
are synthetic, which scans are left-handed or bad), child ``1 + i`` everything of scene
``i`` (bin, clutter, scanner poses, noise). The same arguments give byte-identical arrays.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from binpose._deps import import_open3d
from binpose.errors import BinposeError, DataRootError
from binpose.io_utils import atomic_write_text
from binpose.jsontypes import JsonDict
from binpose.scans import mark_synthetic, write_scan

from .bins import (
    BIN_CLASSES,
    BinSpec,
    bin_corners,
    sample_bin_spec,
    sample_random_bin_spec,
    write_bin_stl,
)
from .meshes import make_transform
from .prior import CameraPrior, load_real_poses, sample_prior_pose
from .scanner import REFERENCE_CAMERA, PinholeCamera, RayScene, ScannerModel, simulate_scan
from .scene import BinScene, SceneVariety, build_scene, sample_camera_pose

if TYPE_CHECKING:
    from tqdm import tqdm

__all__ = [
    "DEFAULT_BIN_CLASSES",
    "SceneSummary",
    "SimulationOptions",
    "SimulationSummary",
    "perturb_transform",
    "simulate_dataset",
]

DEFAULT_BIN_CLASSES: tuple[str, ...] = tuple(BIN_CLASSES)
"""Scene ``i`` gets class ``DEFAULT_BIN_CLASSES[i % 6]`` (the grey box first)."""

_SCENE_DIR_RE = re.compile(r"^sim\d{3,}_[a-z_]+$")


@dataclass
class SceneSummary:
    """What was written for one scene.

    Attributes:
        dir: the scene folder.
        bin: the bin's shape (class name and extents, mm).
        synthetic: whether the scene is synthetic-like.
        scans: annotation paths written, in order (``_bad`` ones included).
        poses: the true (4, 4) float64 ``T_cam_bin`` (mm) of each scan, in the same order
            (what the annotation holds after the reader's det fix, except for ``_bad``).
        valid_fraction: mean share of valid pixels over the scene's scans.
        noise_scale: the factor on the scanner's random errors drawn for this scene
            (``noise_scale_range``), 1.0 without domain randomisation.
        focal_scale: the factor on the reference camera's focal length for this scene
            (``focal_scale_range``), 1.0 for the PhoXi.
        full: whether the bin is full (:attr:`SceneVariety.full_prob`).
    """

    dir: Path
    bin: BinSpec
    synthetic: bool
    scans: list[Path] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)
    valid_fraction: float = 0.0
    noise_scale: float = 1.0
    focal_scale: float = 1.0
    full: bool = False


@dataclass
class SimulationSummary:
    """What :func:`simulate_dataset` wrote.

    Attributes:
        root: the dataset root.
        width, height: image size in pixels.
        seed: the seed.
        scenes: one :class:`SceneSummary` per scene folder.
        left_handed: annotation paths written with det = -1.
        bad: annotation paths written as ``scan_NNN_bad.txt``.
        seconds: wall-clock time spent.
    """

    root: Path
    width: int
    height: int
    seed: int
    scenes: list[SceneSummary]
    left_handed: list[Path]
    bad: list[Path]
    seconds: float

    @property
    def scans(self) -> int:
        return sum(len(s.scans) for s in self.scenes)

    @property
    def synthetic_scans(self) -> int:
        return sum(len(s.scans) for s in self.scenes if s.synthetic)

    @property
    def real_scans(self) -> int:
        return self.scans - self.synthetic_scans

    @property
    def valid_fraction(self) -> float:
        """Mean share of valid pixels over all scans."""
        n = self.scans
        return sum(s.valid_fraction * len(s.scans) for s in self.scenes) / n if n else 0.0

    def to_dict(self) -> JsonDict:
        """A JSON-able form (paths as strings)."""
        return {
            "root": str(self.root),
            "width": self.width,
            "height": self.height,
            "seed": self.seed,
            "scans": self.scans,
            "real_scans": self.real_scans,
            "synthetic_scans": self.synthetic_scans,
            "left_handed": [str(p) for p in self.left_handed],
            "bad": [str(p) for p in self.bad],
            "valid_fraction": round(self.valid_fraction, 4),
            "seconds": round(self.seconds, 3),
            "scenes": [
                {
                    "dir": str(s.dir),
                    "bin": asdict(s.bin),
                    "synthetic": s.synthetic,
                    "scans": len(s.scans),
                    "valid_fraction": round(s.valid_fraction, 4),
                    "noise_scale": round(s.noise_scale, 4),
                    "focal_scale": round(s.focal_scale, 4),
                    "full": s.full,
                }
                for s in self.scenes
            ],
        }


def perturb_transform(
    rng: np.random.Generator,
    T: np.ndarray,
    angle_deg: tuple[float, float] = (15.0, 40.0),
    shift_mm: tuple[float, float] = (20.0, 60.0),
) -> np.ndarray:
    """A deliberately wrong annotation: ``T`` turned about a random axis and shifted.

    Args:
        rng: the random generator.
        T: (4, 4) bin -> camera transform, mm.
        angle_deg: range of the rotation error, degrees (about the bin origin).
        shift_mm: range of the translation error, mm.

    Returns:
        (4, 4) float64, proper rotation.
    """
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    ang = np.radians(rng.uniform(*angle_deg))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    dR = np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K  # Rodrigues
    d = rng.normal(size=3)
    d *= rng.uniform(*shift_mm) / np.linalg.norm(d)
    out = np.asarray(T, dtype=np.float64).copy()
    out[:3, :3] = out[:3, :3] @ dR
    out[:3, 3] += d
    return out


def _exact_pick(rng: np.random.Generator, n: int, share: float, exclude: set[int]) -> set[int]:
    pool = np.array(sorted(set(range(n)) - exclude), dtype=np.int64)
    k = min(len(pool), round(share * n))
    return set() if k == 0 else {int(i) for i in rng.choice(pool, size=k, replace=False)}


def _check_share(name: str, value: float) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise BinposeError(f"{name} must be a share in [0, 1], got {value}")
    return value


def _prepare_root(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise DataRootError(f"{out}: exists and is not a folder")
    if out.is_dir():
        entries = list(out.iterdir())
        if entries and not overwrite:
            raise DataRootError(
                f"{out}: folder is not empty; choose a new --out or pass --overwrite "
                "(which replaces the simulator's scene folders sim*_* there)"
            )
        for entry in entries:
            if entry.is_dir() and _SCENE_DIR_RE.match(entry.name):
                shutil.rmtree(entry)
    out.mkdir(parents=True, exist_ok=True)


@dataclass(frozen=True)
class SimulationOptions:
    """The generator settings of :func:`simulate_dataset`, checked where they are built.

    Attributes:
        scenes: number of scene folders (>= 1).
        scans_per_scene: scans per scene (1..1000; NNN has 3 digits).
        width, height: image size in pixels; the reference camera (2064 x 1544,
            f = 2362 px) is scaled to it (:attr:`camera`).
        seed: the random seed; the same settings give byte-identical files' arrays.
        synthetic_share: share of scenes written synthetic-like (``round(share * scenes)``).
        left_handed_share: share of the real-like scans annotated left-handed (det = -1).
        bad_share: share of the real-like scans written as ``scan_NNN_bad.txt``.
        clutter: False: only the floor and the bin (no pallet, boxes, second bin, items).
        bin_classes: size classes to cycle through (keys of ``BIN_CLASSES``); empty: all
            six, the grey box first.
        size_jitter: relative random change of each bin extent (0: the exact classes).
        max_tilt_deg: largest tilt between the bin's z axis and the view direction.
        distance_mm: (lo, hi) range of the bin origin's distance from the camera, mm
            (drawn around 1200 mm +-20 % and kept inside the range).
        scanner: the scanner physics; default :class:`ScannerModel` ().
        noise_scale_range: domain randomisation of the scanner: each scene draws a factor
            uniform in ``(lo, hi)`` for the scanner's random errors
            (:meth:`ScannerModel.with_noise_scale`); None (default): every scene uses
            ``scanner`` as given (and the random streams are those of earlier versions).
        pose_prior: where the scanner stands (:class:`~data_tools.simulator.prior.CameraPrior`);
            the default ``legacy`` prior is the draw of ``distance_mm`` and ``max_tilt_deg``.
        variety: full bins, pads, walls, dark bins (:class:`SceneVariety`; default none).
        random_size_share: share of scenes whose bin size is drawn beyond the six classes
            (:func:`~data_tools.simulator.bins.sample_random_bin_spec`, outer length in
            ``random_length_mm``), drawn per scene.
        random_length_mm: (lo, hi) outer length of those bins, mm.
        draft_share: share of scenes whose bin has drafted (tapered) walls, drawn per scene.
        draft_deg: (lo, hi) the draft angle of those bins, degrees (<= 10).
        flange_share: share of the class bins given a wider rim or flange (12..30 mm).
        focal_scale_range: other scanners: each scene scales the camera's focal length by
            a factor uniform in (lo, hi) (0.6..1.7 spans common structured-light and
            depth cameras); None: the PhoXi's intrinsics scaled to the image size.
        bin_specs: exact bins to cycle through instead of ``bin_classes`` (catalogue bins,
            ``data simulate --bin``; no size jitter); empty: the class table.

    Any of the last nine left at its default draws nothing extra from the generator, so
    roots simulated before they existed reproduce exactly.

    The values are normalised when built: ints as ints, shares and ranges as floats.

    Raises:
        BinposeError: an unusable value (the message names the argument).
    """

    scenes: int = 6
    scans_per_scene: int = 12
    width: int = 516
    height: int = 386
    seed: int = 0
    synthetic_share: float = 1 / 3
    left_handed_share: float = 0.33
    bad_share: float = 0.05
    clutter: bool = True
    bin_classes: tuple[str, ...] = DEFAULT_BIN_CLASSES
    size_jitter: float = 0.1
    max_tilt_deg: float = 40.0
    distance_mm: tuple[float, float] = (800.0, 1800.0)
    scanner: ScannerModel = field(default_factory=ScannerModel)
    noise_scale_range: tuple[float, float] | None = None
    pose_prior: CameraPrior = field(default_factory=CameraPrior)
    variety: SceneVariety = field(default_factory=SceneVariety)
    random_size_share: float = 0.0
    random_length_mm: tuple[float, float] = (300.0, 760.0)
    draft_share: float = 0.0
    draft_deg: tuple[float, float] = (0.0, 8.0)
    flange_share: float = 0.0
    focal_scale_range: tuple[float, float] | None = None
    bin_specs: tuple[BinSpec, ...] = ()

    @property
    def shapes_vary(self) -> bool:
        """Whether a scene draws its bin's shape beyond the class table (sizes, draft, flange)."""
        return bool(self.random_size_share or self.draft_share or self.flange_share)

    def __post_init__(self) -> None:
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        scenes, width, height, seed = self.scenes, self.width, self.height, self.seed
        if isinstance(scenes, bool) or int(scenes) < 1:
            raise BinposeError(f"scenes must be >= 1, got {scenes}")
        if not 1 <= int(self.scans_per_scene) <= 1000:
            raise BinposeError(f"scans_per_scene must be in 1..1000, got {self.scans_per_scene}")
        if int(width) < 8 or int(height) < 6 or int(width) > 8192 or int(height) > 8192:
            raise BinposeError(f"image size must be within 8x6 .. 8192x8192, got {width}x{height}")
        if isinstance(seed, bool) or int(seed) < 0:
            raise BinposeError(f"seed must be a non-negative integer, got {seed}")
        for name in ("scenes", "scans_per_scene", "width", "height", "seed"):
            put(name, int(getattr(self, name)))
        for name in ("synthetic_share", "left_handed_share", "bad_share"):
            put(name, _check_share(name, getattr(self, name)))
        if self.left_handed_share + self.bad_share > 1.0:
            raise BinposeError("left_handed_share + bad_share must not exceed 1")
        classes = tuple(self.bin_classes) if self.bin_classes else DEFAULT_BIN_CLASSES
        unknown = [c for c in classes if c not in BIN_CLASSES]
        if unknown:
            raise BinposeError(f"unknown bin class(es) {unknown}; known: {', '.join(BIN_CLASSES)}")
        if not 0.0 <= self.size_jitter < 0.5:
            raise BinposeError(f"size_jitter must be in [0, 0.5), got {self.size_jitter}")
        if not 0.0 <= self.max_tilt_deg < 60.0:
            raise BinposeError(
                "max_tilt_deg must be in [0, 60) degrees (bins face the scanner, R_zz <= -0.5), "
                f"got {self.max_tilt_deg}"
            )
        lo_d, hi_d = (float(v) for v in self.distance_mm)
        if not (0.0 < lo_d < hi_d and np.isfinite(hi_d)):
            raise BinposeError(
                f"distance_mm must be (lo, hi) mm with 0 < lo < hi, got {self.distance_mm}"
            )
        if self.noise_scale_range is not None:
            lo_n, hi_n = (float(v) for v in self.noise_scale_range)
            if not (0.0 <= lo_n <= hi_n and np.isfinite(hi_n)):
                raise BinposeError(
                    "noise_scale_range must be (lo, hi) with 0 <= lo <= hi, "
                    f"got {self.noise_scale_range}"
                )
            put("noise_scale_range", (lo_n, hi_n))
        put("bin_classes", classes)
        put("distance_mm", (lo_d, hi_d))
        for name in ("random_size_share", "draft_share", "flange_share"):
            put(name, _check_share(name, getattr(self, name)))
        for name in ("random_length_mm", "draft_deg", "focal_scale_range"):
            value = getattr(self, name)
            if value is None:
                continue
            lo, hi = (float(v) for v in value)
            if not (0.0 <= lo <= hi and np.isfinite(hi)):
                raise BinposeError(f"{name} must be (lo, hi) with 0 <= lo <= hi, got {value}")
            put(name, (lo, hi))
        if self.draft_deg[1] > 10.0:
            raise BinposeError(f"draft_deg must be at most 10 degrees, got {self.draft_deg}")
        if self.random_length_mm[0] < 150.0:
            raise BinposeError(
                f"random_length_mm must start at >= 150 mm, got {self.random_length_mm}"
            )
        if self.focal_scale_range is not None and self.focal_scale_range[0] <= 0.0:
            raise BinposeError(f"focal_scale_range must be > 0, got {self.focal_scale_range}")

    @property
    def camera(self) -> PinholeCamera:
        """The reference camera (2064 x 1544, f = 2362 px) scaled to ``width x height``."""
        return REFERENCE_CAMERA.scaled(self.width, self.height)


@dataclass(frozen=True)
class _Plan:
    """What is drawn once per dataset: the scenes' seeds, which scenes are synthetic, which
    real-like scans (scene, scan) are written left-handed or as ``_bad``."""

    children: list[np.random.SeedSequence]
    synthetic: set[int]
    left_keys: set[tuple[int, int]]
    bad_keys: set[tuple[int, int]]


def _draw_plan(opts: SimulationOptions) -> _Plan:
    """Child 0 of ``SeedSequence(seed)`` draws the plan; child ``1 + i`` is scene ``i``'s."""
    children = np.random.SeedSequence(opts.seed).spawn(opts.scenes + 1)
    plan = np.random.default_rng(children[0])
    synthetic = _exact_pick(plan, opts.scenes, opts.synthetic_share, set())
    real_keys = [
        (i, j)
        for i in range(opts.scenes)
        if i not in synthetic
        for j in range(opts.scans_per_scene)
    ]
    n_real = len(real_keys)
    bad_idx = _exact_pick(plan, n_real, opts.bad_share, set())
    left_idx = _exact_pick(plan, n_real, opts.left_handed_share, bad_idx)
    return _Plan(
        children=children,
        synthetic=synthetic,
        left_keys={real_keys[k] for k in left_idx},
        bad_keys={real_keys[k] for k in bad_idx},
    )


@dataclass
class _SceneSetup:
    """One scene, ready to scan: its generator, geometry, tints and scanner."""

    rng: np.random.Generator
    spec: BinSpec
    scene: BinScene
    ray_scene: RayScene
    tints: np.ndarray
    scanner: ScannerModel
    noise_scale: float
    camera: PinholeCamera
    focal_scale: float = 1.0


def _scene_bin(opts: SimulationOptions, rng: np.random.Generator, i: int) -> BinSpec:
    """Scene ``i``'s bin: its class jittered; with shape variety (drawn from a generator
    spawned from the scene's only then) a size beyond the table, a flange, a draft."""
    spec = sample_bin_spec(rng, opts.bin_classes[i % len(opts.bin_classes)], opts.size_jitter)
    if opts.bin_specs:  # the named catalogue bins, exactly (the draw above keeps the streams)
        return opts.bin_specs[i % len(opts.bin_specs)]
    if not opts.shapes_vary:
        return spec
    srng = np.random.default_rng(rng.integers(2**63))
    if srng.random() < opts.random_size_share:
        spec = sample_random_bin_spec(srng, opts.random_length_mm)
    elif srng.random() < opts.flange_share:
        try:
            spec = dataclasses.replace(
                spec,
                rim_width=round(float(srng.uniform(12.0, 30.0)), 1),
                rim_height=round(float(srng.uniform(12.0, 25.0)), 1),
            )
        except ValueError:
            pass  # too small a bin for that flange: keep its own rim
    if srng.random() < opts.draft_share:
        try:
            spec = dataclasses.replace(
                spec, draft_deg=round(float(srng.uniform(*opts.draft_deg)), 2)
            )
        except ValueError:
            pass  # the draft would close this bin's cavity: straight walls
    return spec


def _set_up_scene(opts: SimulationOptions, plan: _Plan, i: int) -> _SceneSetup:
    """Scene ``i``'s bin, clutter, tints and noise factor, drawn in this order from its
    own generator (the scanner poses and noise follow from the same generator)."""
    rng = np.random.default_rng(plan.children[1 + i])
    spec = _scene_bin(opts, rng, i)
    scene = build_scene(rng, spec, clutter=opts.clutter, variety=opts.variety)
    tints = rng.uniform(0.55, 1.0, size=(len(scene.objects) + 1, 3)).astype(np.float32)
    tints[-1] = 0.0  # label -1: nothing hit
    ray_scene = RayScene(scene.objects)
    scanner, noise = opts.scanner, 1.0
    if opts.noise_scale_range is not None:
        noise = float(rng.uniform(*opts.noise_scale_range))
        scanner = scanner.with_noise_scale(noise)
    camera, focal = opts.camera, 1.0
    if opts.focal_scale_range is not None:
        focal = float(rng.uniform(*opts.focal_scale_range))
        camera = dataclasses.replace(camera, fx=camera.fx * focal, fy=camera.fy * focal)
    return _SceneSetup(rng, spec, scene, ray_scene, tints, scanner, noise, camera, focal)


def _annotation_of(
    plan: _Plan, key: tuple[int, int], T_cam_bin: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, str]:
    """The transform written for scan ``key`` and the file suffix: deliberately wrong for
    a ``_bad`` scan, left-handed (the bin's y column negated) for a left-handed one."""
    if key in plan.bad_keys:
        return perturb_transform(rng, T_cam_bin), "_bad"
    if key in plan.left_keys:
        return T_cam_bin @ make_transform(np.diag([1.0, -1.0, 1.0])), ""
    return T_cam_bin, ""


def _scanner_pose(opts: SimulationOptions, setup: _SceneSetup) -> np.ndarray:
    """A scanner pose ``T_cam_world`` (4, 4) for one scan, from the options' prior."""
    if opts.pose_prior.kind == "legacy":
        return sample_camera_pose(
            setup.rng,
            setup.scene,
            setup.camera,
            distance_mm=opts.distance_mm,
            max_tilt_deg=opts.max_tilt_deg,
        )
    T_cam_bin = sample_prior_pose(setup.rng, opts.pose_prior, setup.spec, setup.camera)
    return T_cam_bin @ np.linalg.inv(setup.scene.T_world_bin)


FILL_TRUTH_NAME = "fill_truth.json"
"""Per scene: the bin's true fill (:func:`scene_fill_truth`), for the fill benchmark."""


def scene_fill_truth(scene: BinScene) -> JsonDict:
    """The true fill of a scene's bin: its contents seen straight down the bin's z axis.

    A top-down ray cast (bin frame) of the bin and the items in it, over the bin's floor
    region (:func:`binpose.bins.fill.cavity_of`): the top surface at every 4 mm cell,
    scored by :func:`binpose.bins.fill.fill_from_points` (the definition the prediction
    uses). ``empty`` is the truth itself: no item lies in the bin.

    Returns:
        ``FillLevel.to_dict()`` of the truth, with ``items`` (how many lie in the bin).
    """
    from binpose.bins.fill import cavity_of, fill_from_points
    from binpose.refine.bin_model import BinModel

    o3d = import_open3d()
    cavity = cavity_of(BinModel(scene.bin_mesh.vertices, scene.bin_mesh.triangles))
    T_bin_world = np.linalg.inv(scene.T_world_bin)
    items = [o.mesh.transformed(T_bin_world) for o in scene.objects if o.label == "item"]
    ray_scene = o3d.t.geometry.RaycastingScene()
    for m in [scene.bin_mesh, *items]:
        ray_scene.add_triangles(
            o3d.core.Tensor(m.vertices.astype(np.float32)),
            o3d.core.Tensor(m.triangles.astype(np.uint32)),
        )
    jj, ii = np.nonzero(cavity.mask)
    x, y = cavity.x0 + ii * cavity.step, cavity.y0 + jj * cavity.step
    top = cavity.rim_z + 2000.0
    rays = np.zeros((len(x), 6), dtype=np.float32)
    rays[:, 0], rays[:, 1], rays[:, 2], rays[:, 5] = x, y, top, -1.0
    t = ray_scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    points = np.column_stack([x, y, top - t])
    truth = fill_from_points(points[np.isfinite(t)], cavity).to_dict()
    truth["empty"] = not items
    truth["items"] = len(items)
    return truth


def write_fill_truth(scene: BinScene, path: Path) -> None:
    """Write :func:`scene_fill_truth` as JSON, atomically."""

    atomic_write_text(path, json.dumps(scene_fill_truth(scene), indent=2) + "\n")


def _simulate_scene(
    opts: SimulationOptions,
    plan: _Plan,
    i: int,
    out: Path,
    bar: tqdm,
) -> tuple[SceneSummary, list[Path], list[Path]]:
    """Write scene ``i``: its folder, ``bin.stl``, the flag file and every scan.

    Returns:
        The scene's summary, and the annotation paths written left-handed and ``_bad``.
    """

    setup = _set_up_scene(opts, plan, i)
    scene, rng = setup.scene, setup.rng
    scene_dir = out / f"sim{i:03d}_{setup.spec.name}"
    is_syn = i in plan.synthetic
    scene_dir.mkdir(parents=True, exist_ok=True)
    write_bin_stl(scene.bin_mesh, scene_dir / "bin.stl")
    write_fill_truth(scene, scene_dir / FILL_TRUTH_NAME)
    if is_syn:
        mark_synthetic(scene_dir)
    summary = SceneSummary(
        dir=scene_dir,
        bin=setup.spec,
        synthetic=is_syn,
        noise_scale=setup.noise_scale,
        focal_scale=setup.focal_scale,
        full=scene.full,
    )
    camera = setup.camera
    corners_bin = bin_corners(setup.spec)
    left_paths: list[Path] = []
    bad_paths: list[Path] = []
    valid_sum = 0.0
    for j in range(opts.scans_per_scene):
        T_cam_world = _scanner_pose(opts, setup)
        sim = simulate_scan(setup.ray_scene, T_cam_world, camera, setup.scanner, rng)
        T_cam_bin = T_cam_world @ scene.T_world_bin
        valid_sum += float(sim.valid.mean())
        T_written, suffix = _annotation_of(plan, (i, j), T_cam_bin, rng)
        corners = None
        if not is_syn:
            # the box corners mapped by the annotation as written (its y extent is
            # symmetric, so a left-handed T maps the same set of corners)
            corners = corners_bin @ T_written[:3, :3].T + T_written[:3, 3]
            texture = sim.intensity
        else:
            texture = np.clip(sim.intensity[..., None] * setup.tints[sim.labels], 0.0, 1.0)
        path = write_scan(
            scene_dir, j, sim.xyz, texture, T_written, corners, synthetic=is_syn, suffix=suffix
        )
        summary.scans.append(path)
        summary.poses.append(T_cam_bin)
        if suffix:
            bad_paths.append(path)
        elif (i, j) in plan.left_keys:
            left_paths.append(path)
        bar.update(1)
    summary.valid_fraction = valid_sum / opts.scans_per_scene
    return summary, left_paths, bad_paths


_DEFAULTS = SimulationOptions()


def simulate_dataset(
    out: str | Path,
    *,
    scenes: int = _DEFAULTS.scenes,
    scans_per_scene: int = _DEFAULTS.scans_per_scene,
    width: int = _DEFAULTS.width,
    height: int = _DEFAULTS.height,
    seed: int = _DEFAULTS.seed,
    synthetic_share: float = _DEFAULTS.synthetic_share,
    left_handed_share: float = _DEFAULTS.left_handed_share,
    bad_share: float = _DEFAULTS.bad_share,
    clutter: bool = _DEFAULTS.clutter,
    bin_classes: Sequence[str] | None = None,
    size_jitter: float = _DEFAULTS.size_jitter,
    max_tilt_deg: float = _DEFAULTS.max_tilt_deg,
    distance_mm: tuple[float, float] = _DEFAULTS.distance_mm,
    scanner: ScannerModel | None = None,
    noise_scale_range: tuple[float, float] | None = None,
    pose_prior: CameraPrior | None = None,
    variety: SceneVariety | None = None,
    random_size_share: float = _DEFAULTS.random_size_share,
    random_length_mm: tuple[float, float] = _DEFAULTS.random_length_mm,
    draft_share: float = _DEFAULTS.draft_share,
    draft_deg: tuple[float, float] = _DEFAULTS.draft_deg,
    flange_share: float = _DEFAULTS.flange_share,
    focal_scale_range: tuple[float, float] | None = None,
    bin_specs: Sequence[BinSpec] = (),
    overwrite: bool = False,
    progress: bool = True,
) -> SimulationSummary:
    """Write a dataset root of simulated scans in the bin dataset's exact format.

    The steps: the settings are checked (:class:`SimulationOptions`), the root prepared,
    the plan drawn (which scenes are synthetic, which scans left-handed or ``_bad``), then
    each scene is built and scanned from its own generator.

    Args:
        out: the dataset root to create (must be empty or new unless ``overwrite``).
        scenes, scans_per_scene, width, height, seed, synthetic_share, left_handed_share,
            bad_share, clutter, bin_classes, size_jitter, max_tilt_deg, distance_mm,
            scanner, noise_scale_range, pose_prior, variety, random_size_share,
            random_length_mm, draft_share, draft_deg, flange_share, focal_scale_range,
            bin_specs: the generator settings, documented (and checked)
            as the attributes of :class:`SimulationOptions`; ``bin_classes`` None and
            ``scanner`` None are the defaults (all six classes, ``ScannerModel()``).
        overwrite: replace the simulator's scene folders in a non-empty ``out``.
        progress: show a tqdm progress bar.

    Returns:
        A :class:`SimulationSummary`.

    Raises:
        BinposeError: on unusable arguments (the message names the argument).
        DataRootError: when ``out`` is not usable.
    """
    t_start = time.perf_counter()
    opts = SimulationOptions(
        scenes=scenes,
        scans_per_scene=scans_per_scene,
        width=width,
        height=height,
        seed=seed,
        synthetic_share=synthetic_share,
        left_handed_share=left_handed_share,
        bad_share=bad_share,
        clutter=clutter,
        bin_classes=tuple(bin_classes or ()),
        size_jitter=size_jitter,
        max_tilt_deg=max_tilt_deg,
        distance_mm=distance_mm,
        scanner=scanner or ScannerModel(),
        noise_scale_range=noise_scale_range,
        pose_prior=pose_prior or CameraPrior(),
        variety=variety or SceneVariety(),
        random_size_share=random_size_share,
        random_length_mm=random_length_mm,
        draft_share=draft_share,
        draft_deg=draft_deg,
        flange_share=flange_share,
        focal_scale_range=focal_scale_range,
        bin_specs=tuple(bin_specs),
    )
    return _write_root(opts, Path(out), overwrite, progress, t_start)


def _write_root(
    opts: SimulationOptions, out: Path, overwrite: bool, progress: bool, t_start: float
) -> SimulationSummary:
    """Prepare ``out``, draw the plan and write every scene of ``opts`` (a tqdm bar over
    the scans unless ``progress`` is False); ``t_start`` is the ``perf_counter`` the run
    began at (for :attr:`SimulationSummary.seconds`)."""
    from tqdm import tqdm

    if opts.pose_prior.kind == "real":  # missing annotations fail before anything is written
        load_real_poses(opts.pose_prior.annotations)
    _prepare_root(out, overwrite)
    plan = _draw_plan(opts)
    summaries: list[SceneSummary] = []
    left_paths: list[Path] = []
    bad_paths: list[Path] = []
    with tqdm(
        total=opts.scenes * opts.scans_per_scene,
        desc=f"simulating {opts.width}x{opts.height}",
        unit="scan",
        disable=not progress,
        leave=False,
    ) as bar:
        for i in range(opts.scenes):
            summary, left, bad = _simulate_scene(opts, plan, i, out, bar)
            summaries.append(summary)
            left_paths += left
            bad_paths += bad
    return SimulationSummary(
        root=out,
        width=opts.width,
        height=opts.height,
        seed=opts.seed,
        scenes=summaries,
        left_handed=left_paths,
        bad=bad_paths,
        seconds=time.perf_counter() - t_start,
    )
