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

import re
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from binpose.errors import BinposeError, DataRootError

from .bins import BIN_CLASSES, BinSpec, bin_corners, sample_bin_spec, write_bin_stl
from .meshes import make_transform
from .scanner import REFERENCE_CAMERA, PinholeCamera, RayScene, ScannerModel, simulate_scan
from .scene import build_scene, sample_camera_pose

__all__ = [
    "DEFAULT_BIN_CLASSES",
    "SceneSummary",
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
    """

    dir: Path
    bin: BinSpec
    synthetic: bool
    scans: list[Path] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)
    valid_fraction: float = 0.0
    noise_scale: float = 1.0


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

    def to_dict(self) -> dict[str, Any]:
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


def simulate_dataset(
    out: str | Path,
    *,
    scenes: int = 6,
    scans_per_scene: int = 12,
    width: int = 516,
    height: int = 386,
    seed: int = 0,
    synthetic_share: float = 1 / 3,
    left_handed_share: float = 0.33,
    bad_share: float = 0.05,
    clutter: bool = True,
    bin_classes: Sequence[str] | None = None,
    size_jitter: float = 0.1,
    max_tilt_deg: float = 40.0,
    distance_mm: tuple[float, float] = (800.0, 1800.0),
    scanner: ScannerModel | None = None,
    noise_scale_range: tuple[float, float] | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> SimulationSummary:
    """Write a dataset root of simulated scans in the bin dataset's exact format.

    Args:
        out: the dataset root to create (must be empty or new unless ``overwrite``).
        scenes: number of scene folders (>= 1).
        scans_per_scene: scans per scene (1..1000; NNN has 3 digits).
        width, height: image size in pixels; the reference camera (2064 x 1544,
            f = 2362 px) is scaled to it.
        seed: the random seed; the same arguments give byte-identical files' arrays.
        synthetic_share: share of scenes written synthetic-like (``round(share * scenes)``).
        left_handed_share: share of the real-like scans annotated left-handed (det = -1).
        bad_share: share of the real-like scans written as ``scan_NNN_bad.txt``.
        clutter: False: only the floor and the bin (no pallet, boxes, second bin, items).
        bin_classes: size classes to cycle through (keys of ``BIN_CLASSES``); default all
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
        overwrite: replace the simulator's scene folders in a non-empty ``out``.
        progress: show a tqdm progress bar.

    Returns:
        A :class:`SimulationSummary`.

    Raises:
        BinposeError: on unusable arguments (the message names the argument).
        DataRootError: when ``out`` is not usable.
    """
    from tqdm import tqdm

    from binpose.scans import mark_synthetic, write_scan

    t_start = time.perf_counter()
    if isinstance(scenes, bool) or int(scenes) < 1:
        raise BinposeError(f"scenes must be >= 1, got {scenes}")
    if not 1 <= int(scans_per_scene) <= 1000:
        raise BinposeError(f"scans_per_scene must be in 1..1000, got {scans_per_scene}")
    if int(width) < 8 or int(height) < 6 or int(width) > 8192 or int(height) > 8192:
        raise BinposeError(f"image size must be within 8x6 .. 8192x8192, got {width}x{height}")
    if isinstance(seed, bool) or int(seed) < 0:
        raise BinposeError(f"seed must be a non-negative integer, got {seed}")
    synthetic_share = _check_share("synthetic_share", synthetic_share)
    left_handed_share = _check_share("left_handed_share", left_handed_share)
    bad_share = _check_share("bad_share", bad_share)
    if left_handed_share + bad_share > 1.0:
        raise BinposeError("left_handed_share + bad_share must not exceed 1")
    classes = tuple(bin_classes) if bin_classes else DEFAULT_BIN_CLASSES
    unknown = [c for c in classes if c not in BIN_CLASSES]
    if unknown:
        raise BinposeError(f"unknown bin class(es) {unknown}; known: {', '.join(BIN_CLASSES)}")
    if not 0.0 <= size_jitter < 0.5:
        raise BinposeError(f"size_jitter must be in [0, 0.5), got {size_jitter}")
    if not 0.0 <= max_tilt_deg < 60.0:
        raise BinposeError(
            f"max_tilt_deg must be in [0, 60) degrees (bins face the scanner, R_zz <= -0.5), "
            f"got {max_tilt_deg}"
        )
    lo_d, hi_d = (float(v) for v in distance_mm)
    if not (0.0 < lo_d < hi_d and np.isfinite(hi_d)):
        raise BinposeError(f"distance_mm must be (lo, hi) mm with 0 < lo < hi, got {distance_mm}")
    scenes, scans_per_scene = int(scenes), int(scans_per_scene)
    width, height = int(width), int(height)
    scanner = scanner or ScannerModel()
    if noise_scale_range is not None:
        lo_n, hi_n = (float(v) for v in noise_scale_range)
        if not (0.0 <= lo_n <= hi_n and np.isfinite(hi_n)):
            raise BinposeError(
                f"noise_scale_range must be (lo, hi) with 0 <= lo <= hi, got {noise_scale_range}"
            )
    camera: PinholeCamera = REFERENCE_CAMERA.scaled(width, height)
    out = Path(out)
    _prepare_root(out, overwrite)

    # the plan: which scenes are synthetic, which real scans are left-handed or bad
    children = np.random.SeedSequence(seed).spawn(scenes + 1)
    plan = np.random.default_rng(children[0])
    synthetic = _exact_pick(plan, scenes, synthetic_share, set())
    real_keys = [
        (i, j) for i in range(scenes) if i not in synthetic for j in range(scans_per_scene)
    ]
    n_real = len(real_keys)
    bad_idx = _exact_pick(plan, n_real, bad_share, set())
    left_idx = _exact_pick(plan, n_real, left_handed_share, bad_idx)
    bad_keys = {real_keys[k] for k in bad_idx}
    left_keys = {real_keys[k] for k in left_idx}

    summaries: list[SceneSummary] = []
    left_paths: list[Path] = []
    bad_paths: list[Path] = []
    bar = tqdm(
        total=scenes * scans_per_scene,
        desc=f"simulating {width}x{height}",
        unit="scan",
        disable=not progress,
        leave=False,
    )
    try:
        for i in range(scenes):
            rng = np.random.default_rng(children[1 + i])
            spec = sample_bin_spec(rng, classes[i % len(classes)], size_jitter)
            scene = build_scene(rng, spec, clutter=clutter)
            tints = rng.uniform(0.55, 1.0, size=(len(scene.objects) + 1, 3)).astype(np.float32)
            tints[-1] = 0.0  # label -1: nothing hit
            ray_scene = RayScene(scene.objects)
            scene_scanner, scene_noise = scanner, 1.0
            if noise_scale_range is not None:
                scene_noise = float(rng.uniform(lo_n, hi_n))
                scene_scanner = scanner.with_noise_scale(scene_noise)
            scene_dir = out / f"sim{i:03d}_{spec.name}"
            is_syn = i in synthetic
            scene_dir.mkdir(parents=True, exist_ok=True)
            write_bin_stl(scene.bin_mesh, scene_dir / "bin.stl")
            if is_syn:
                mark_synthetic(scene_dir)
            summary = SceneSummary(
                dir=scene_dir, bin=spec, synthetic=is_syn, noise_scale=scene_noise
            )
            corners_bin = bin_corners(spec)
            valid_sum = 0.0
            for j in range(scans_per_scene):
                T_cam_world = sample_camera_pose(
                    rng, scene, camera, distance_mm=(lo_d, hi_d), max_tilt_deg=max_tilt_deg
                )
                sim = simulate_scan(ray_scene, T_cam_world, camera, scene_scanner, rng)
                T_cam_bin = T_cam_world @ scene.T_world_bin
                valid_sum += float(sim.valid.mean())
                suffix = ""
                T_written = T_cam_bin
                if (i, j) in bad_keys:
                    T_written = perturb_transform(rng, T_cam_bin)
                    suffix = "_bad"
                elif (i, j) in left_keys:
                    T_written = T_cam_bin @ make_transform(np.diag([1.0, -1.0, 1.0]))
                corners = None
                if not is_syn:
                    # the box corners mapped by the annotation as written (its y extent is
                    # symmetric, so a left-handed T maps the same set of corners)
                    corners = corners_bin @ T_written[:3, :3].T + T_written[:3, 3]
                    texture = sim.intensity
                else:
                    texture = np.clip(sim.intensity[..., None] * tints[sim.labels], 0.0, 1.0)
                path = write_scan(
                    scene_dir,
                    j,
                    sim.xyz,
                    texture,
                    T_written,
                    corners,
                    synthetic=is_syn,
                    suffix=suffix,
                )
                summary.scans.append(path)
                summary.poses.append(T_cam_bin)
                if suffix:
                    bad_paths.append(path)
                elif (i, j) in left_keys:
                    left_paths.append(path)
                bar.update(1)
            summary.valid_fraction = valid_sum / scans_per_scene
            summaries.append(summary)
    finally:
        bar.close()
    return SimulationSummary(
        root=out,
        width=width,
        height=height,
        seed=int(seed),
        scenes=summaries,
        left_handed=left_paths,
        bad=bad_paths,
        seconds=time.perf_counter() - t_start,
    )
