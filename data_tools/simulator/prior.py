"""Scanner poses as real cells show them: the real dataset's pose prior, and a wide prior.

Three priors for where the scanner stands relative to the scene's bin
(:class:`CameraPrior`):

- ``legacy``: the simulator's original draw (:func:`~data_tools.simulator.scene.sample_camera_pose`:
  800..1800 mm around 1200 +-20 %, tilt <= 40 deg, the whole bin in the image with a 2 %
  margin). Roots simulated before the real prior existed reproduce with it.
- ``real``: resampled from the **real** scans of the bin dataset's ``train_val_*.json``
  annotations (``../shared/real-annotations/``; the ``test_*`` files are never read). A
  draw takes one real scan's bin orientation ``R_cam_bin`` and the position of its bin's
  box centre in the camera frame, jitters both a little (a kernel-density resample:
  rotation 3 deg, depth 4 %, image position 2.5 % of the image) and places the simulated
  bin's box centre there. Distance, tilt, the bin's place in the image and so the share of
  the bin outside the image follow the real scans; what is drawn is a 3D pose, so a
  scanner with other intrinsics sees the same cell with its own field of view.
- ``wide`` draws cover more than the real train/val scans show (the real test split and
  other cells reach 590 mm and 58 deg): distance uniform 590..2000 mm, tilt uniform
  0..60 deg, the bin's box centre anywhere in the central 80 % of the image.
  :attr:`CameraPrior.wide_share` mixes it into ``real``.

Every prior but ``legacy`` keeps a draw only when at least :attr:`CameraPrior.min_visible`
of the bin's box (a 6 x 6 x 6 grid of points inside it) projects into the image in front
of the camera: bins partly out of view down to about half the bin, as in the real data.
Optional ranges (distance, tilt, visible share) turn a prior into a condition of a
held-out root (near, far, steep, partial view).

Frames and units: ``T_cam_bin`` maps bin to camera (OpenCV camera, mm); tilt is the angle
between the bin's z axis and the camera's -z (``R_cam_bin[2, 2] = -cos(tilt)``); the
distance is ``|t_cam_bin|`` (the bin origin's, as in the dataset's README).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from binpose.errors import BinposeError

from .bins import BIN_CLASSES, BinSpec
from .meshes import look_at, rot_z
from .scanner import REFERENCE_CAMERA, PinholeCamera

__all__ = [
    "PRIOR_KINDS",
    "REAL_SCENE_CLASSES",
    "CameraPrior",
    "RealPoses",
    "box_grid",
    "load_real_poses",
    "pose_stats",
    "real_annotations_dir",
    "sample_prior_pose",
    "visible_share",
]

PRIOR_KINDS = ("legacy", "real", "wide")

REAL_SCENE_CLASSES: dict[str, str] = {
    "ElavatedGrayBox": "grey_box",
    "ElevatedGreyBox": "grey_box",
    "ElevatedGreyFullBeer": "grey_box",
    "GrayBoxPad": "grey_box",
    "ShallowGreyBox": "grey_box",
    "TestGray": "grey_box",
    "FirstRealSet": "golden_bin",
    "GoldBinAdditional": "golden_bin",
    "SmallGoldenBox": "golden_bin",
    "TestBin": "golden_bin",
    "TestGold": "golden_bin",
    "LargeWoodenBoxDynamic": "large_wooden_box",
    "LargeWoodenBoxStatic": "large_wooden_box",
    "SmalGreyBasket": "small_grey_basket",
    "SmallWhiteBasket": "small_white_basket",
    "TestCarton": "carton",
}
"""The real PhoXi scenes of the dataset and their bin's size class (from the annotations'
README and the corners, which match :data:`BIN_CLASSES` to the millimetre). The synthetic
scenes (``dataset0..4``, ``synth_*``, ``TestSynth``) and the second camera's
``2025_scene_*`` (intrinsics unknown) are not the PhoXi's pose prior."""

# The kernel of the real prior's resampling (one standard deviation each).
_ROT_JITTER_DEG = 3.0
_DEPTH_JITTER = 0.04
_IMAGE_JITTER = 0.025


def real_annotations_dir() -> Path:
    """The folder of the real annotations: ``$BINPOSE_REAL_ANNOTATIONS``, else
    ``shared/real-annotations`` beside the repository (``../shared`` of its root)."""
    env = os.environ.get("BINPOSE_REAL_ANNOTATIONS")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3] / "shared" / "real-annotations"


@dataclass(frozen=True)
class RealPoses:
    """The real scans' poses that the real prior resamples.

    Attributes:
        R_cam_bin: (N, 3, 3) float64 proper rotations, bin -> camera.
        centre_cam: (N, 3) float64 the bin's outer-box centre in the camera frame, mm.
        t_cam_bin: (N, 3) float64 the bin origin in the camera frame, mm.
        bin_class: (N,) the size class of each scan's bin.
        scene: (N,) the scene folder of each scan.
        source: the folder read.
    """

    R_cam_bin: np.ndarray
    centre_cam: np.ndarray
    t_cam_bin: np.ndarray
    bin_class: tuple[str, ...]
    scene: tuple[str, ...]
    source: Path

    def __len__(self) -> int:
        return len(self.bin_class)

    def transforms(self) -> np.ndarray:
        """(N, 4, 4) float64 ``T_cam_bin``."""
        T = np.tile(np.eye(4), (len(self), 1, 1))
        T[:, :3, :3] = self.R_cam_bin
        T[:, :3, 3] = self.t_cam_bin
        return T


SPLITS = ("train_val", "test")


@lru_cache(maxsize=4)
def load_real_poses(folder: str | Path | None = None, split: str = "train_val") -> RealPoses:
    """The real PhoXi scans of ``<split>_small.json`` and ``<split>_large.json``.

    Entries are de-duplicated by their annotation path (the two files overlap); only the
    scenes of :data:`REAL_SCENE_CLASSES` are kept, with ``proper_transform`` (det +1).
    The pose prior reads ``train_val`` only; ``test`` is for measurement (the root of a
    held-out condition rendered at the real test poses, :func:`~data_tools.simulator.
    replay.simulate_at_real_poses`), never for training or tuning.

    Args:
        folder: the annotations folder; None: :func:`real_annotations_dir`.
        split: ``train_val`` or ``test``.

    Raises:
        BinposeError: the folder or a file is missing or unreadable (one line naming it).
    """
    if split not in SPLITS:
        raise BinposeError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    root = Path(folder) if folder is not None else real_annotations_dir()
    seen: dict[str, dict[str, object]] = {}
    for name in (f"{split}_small.json", f"{split}_large.json"):
        path = root / name
        try:
            entries = json.loads(path.read_text())
        except FileNotFoundError:
            raise BinposeError(
                f"{path}: not found; the real pose prior needs the real annotations "
                "(set BINPOSE_REAL_ANNOTATIONS to their folder)"
            ) from None
        except (OSError, ValueError) as exc:
            raise BinposeError(f"{path}: unreadable ({exc})") from None
        for e in entries:
            seen[str(e["txt_path"]).replace("\\", "/")] = e
    R, c, t, cls, scenes = [], [], [], [], []
    for key in sorted(seen):
        e = seen[key]
        scene = str(e["dir"]).replace("\\", "/").split("/")[0]
        if scene not in REAL_SCENE_CLASSES:
            continue
        T = np.asarray(e["proper_transform"], dtype=np.float64)
        name = REAL_SCENE_CLASSES[scene]
        lo, hi = BIN_CLASSES[name].bounds
        R.append(T[:3, :3])
        t.append(T[:3, 3])
        c.append(T[:3, :3] @ ((lo + hi) / 2) + T[:3, 3])
        cls.append(name)
        scenes.append(scene)
    if not R:
        raise BinposeError(f"{root}: no real PhoXi scan in {split}_small/large.json")
    return RealPoses(
        np.array(R), np.array(c), np.array(t), tuple(cls), tuple(scenes), root.resolve()
    )


def box_grid(spec: BinSpec, n: int = 6) -> np.ndarray:
    """(n**3, 3) float64 points filling the bin's outer box (cell centres), bin frame, mm."""
    lo, hi = spec.bounds
    f = (np.arange(n) + 0.5) / n
    g = np.stack(np.meshgrid(f, f, f, indexing="ij"), -1).reshape(-1, 3)
    return lo + g * (hi - lo)


def visible_share(T_cam_bin: np.ndarray, spec: BinSpec, camera: PinholeCamera) -> float:
    """Share of the bin's outer box (:func:`box_grid`) that projects inside the image in
    front of the camera; ``T_cam_bin`` (4, 4) mm."""
    p = box_grid(spec) @ T_cam_bin[:3, :3].T + T_cam_bin[:3, 3]
    front = p[:, 2] > 1.0
    uv = camera.project(np.where(front[:, None], p, 1.0))
    inside = (
        front
        & (uv[:, 0] >= -0.5)
        & (uv[:, 0] <= camera.width - 0.5)
        & (uv[:, 1] >= -0.5)
        & (uv[:, 1] <= camera.height - 0.5)
    )
    return float(inside.mean())


def pose_stats(
    T_cam_bin: np.ndarray, specs: list[BinSpec], camera: PinholeCamera = REFERENCE_CAMERA
) -> dict[str, np.ndarray]:
    """The four quantities the pose-prior benchmark compares, one value per pose.

    Args:
        T_cam_bin: (N, 4, 4) poses, mm.
        specs: the N bins (for the box centre and the share out of view).
        camera: the intrinsics the image positions and shares refer to.

    Returns:
        ``distance_mm`` (|t|), ``tilt_deg`` (bin z against camera -z), ``u``, ``v`` (the
        box centre's image position as a share of the width, height) and ``outside``
        (share of the box outside the image), each (N,) float64.
    """
    T = np.asarray(T_cam_bin, dtype=np.float64)
    out: dict[str, list[float]] = {k: [] for k in ("distance_mm", "tilt_deg", "u", "v", "outside")}
    for Ti, spec in zip(T, specs, strict=True):
        lo, hi = spec.bounds
        c = Ti[:3, :3] @ ((lo + hi) / 2) + Ti[:3, 3]
        uv = camera.project(c) if c[2] > 1.0 else np.array([np.nan, np.nan])
        out["distance_mm"].append(float(np.linalg.norm(Ti[:3, 3])))
        out["tilt_deg"].append(float(np.degrees(np.arccos(np.clip(-Ti[2, 2], -1.0, 1.0)))))
        out["u"].append(float((uv[0] + 0.5) / camera.width))
        out["v"].append(float((uv[1] + 0.5) / camera.height))
        out["outside"].append(1.0 - visible_share(Ti, spec, camera))
    return {k: np.array(v) for k, v in out.items()}


@dataclass(frozen=True)
class CameraPrior:
    """Where the scanner stands relative to the bin (module docstring).

    Attributes:
        kind: ``legacy``, ``real`` or ``wide``.
        wide_share: with ``real``, the share of draws taken from the wide prior instead.
        min_visible: the least share of the bin's box in the image (not for ``legacy``).
        distance_mm, tilt_deg, visible: optional (lo, hi) ranges a draw must fall in
            (a condition of a held-out root); None: no constraint.
        annotations: the real annotations folder (None: :func:`real_annotations_dir`).
    """

    kind: str = "legacy"
    wide_share: float = 0.0
    min_visible: float = 0.5
    distance_mm: tuple[float, float] | None = None
    tilt_deg: tuple[float, float] | None = None
    visible: tuple[float, float] | None = None
    annotations: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in PRIOR_KINDS:
            raise BinposeError(
                f"pose prior must be one of {', '.join(PRIOR_KINDS)}, got {self.kind!r}"
            )
        if not 0.0 <= self.wide_share <= 1.0:
            raise BinposeError(f"wide_share must be in [0, 1], got {self.wide_share}")
        if not 0.0 < self.min_visible <= 1.0:
            raise BinposeError(f"min_visible must be in (0, 1], got {self.min_visible}")
        for name in ("distance_mm", "tilt_deg", "visible"):
            rng = getattr(self, name)
            if rng is not None:
                lo, hi = (float(v) for v in rng)
                if not lo < hi:
                    raise BinposeError(f"{name} must be (lo, hi) with lo < hi, got {rng}")
                object.__setattr__(self, name, (lo, hi))

    def accepts(self, T_cam_bin: np.ndarray, spec: BinSpec, camera: PinholeCamera) -> bool:
        """Whether a drawn pose (4, 4) meets :attr:`min_visible` and the ranges."""
        vis = visible_share(T_cam_bin, spec, camera)
        if vis < self.min_visible:
            return False
        checks = (
            (self.distance_mm, float(np.linalg.norm(T_cam_bin[:3, 3]))),
            (self.tilt_deg, float(np.degrees(np.arccos(np.clip(-T_cam_bin[2, 2], -1, 1))))),
            (self.visible, vis),
        )
        return all(r is None or r[0] <= value <= r[1] for r, value in checks)


def _small_rotation(rng: np.random.Generator, sigma_deg: float) -> np.ndarray:
    """(3, 3) rotation about a random axis by an angle ~ N(0, sigma) (Rodrigues)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rng.normal(0.0, np.radians(sigma_deg), size=3)).as_matrix()


def _place_centre(R: np.ndarray, centre_cam: np.ndarray, spec: BinSpec) -> np.ndarray:
    """(4, 4) ``T_cam_bin`` with rotation ``R`` whose box centre lies at ``centre_cam``."""
    lo, hi = spec.bounds
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = centre_cam - R @ ((lo + hi) / 2)
    return T


def _draw_real(rng: np.random.Generator, poses: RealPoses, spec: BinSpec) -> np.ndarray:
    """One kernel-density resample of the real poses for ``spec`` (4, 4)."""
    i = int(rng.integers(len(poses)))
    # the symmetry twin looks the same; drawing both keeps the yaw distribution symmetric
    R = _small_rotation(rng, _ROT_JITTER_DEG) @ poses.R_cam_bin[i] @ rot_z(np.pi * rng.integers(2))
    c = poses.centre_cam[i].copy()
    cam = REFERENCE_CAMERA
    c[0] += c[2] * rng.normal(0.0, _IMAGE_JITTER) * cam.width / cam.fx
    c[1] += c[2] * rng.normal(0.0, _IMAGE_JITTER) * cam.height / cam.fy
    c *= float(np.exp(rng.normal(0.0, _DEPTH_JITTER)))
    return _place_centre(R, c, spec)


def _draw_wide(rng: np.random.Generator, spec: BinSpec) -> np.ndarray:
    """A draw of the wide prior (4, 4): distance 590..2000 mm, tilt 0..60 deg, the box
    centre in the central 80 % of the image."""
    tilt = np.radians(rng.uniform(0.0, 60.0))
    az, roll = rng.uniform(0.0, 2.0 * np.pi, size=2)
    dist = float(rng.uniform(590.0, 2000.0))
    view = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    # the camera on the bin's z side, looking at the bin origin; then turned about its own
    # centre so that the box centre's ray goes through a random pixel
    T_bin_cam = look_at(dist * view, np.zeros(3), roll)
    R = T_bin_cam[:3, :3].T
    cam = REFERENCE_CAMERA
    u = rng.uniform(0.1, 0.9) * cam.width
    v = rng.uniform(0.1, 0.9) * cam.height
    ray = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
    ray /= np.linalg.norm(ray)
    lo, hi = spec.bounds
    centre_dist = float(np.linalg.norm(dist * view - (lo + hi) / 2))
    return _place_centre(R, ray * centre_dist, spec)


def sample_prior_pose(
    rng: np.random.Generator,
    prior: CameraPrior,
    spec: BinSpec,
    camera: PinholeCamera,
    max_tries: int = 2000,
) -> np.ndarray:
    """A ``T_cam_bin`` (4, 4) float64, mm, drawn from ``prior`` for the bin ``spec``.

    Args:
        rng: the random generator.
        prior: a ``real`` or ``wide`` prior (``legacy`` is
            :func:`~data_tools.simulator.scene.sample_camera_pose`).
        spec: the scene's bin (its box decides the share in view).
        camera: the simulated scanner's intrinsics.
        max_tries: rejection-sampling budget.

    Raises:
        BinposeError: no draw met the prior's constraints within ``max_tries``.
    """
    if prior.kind == "legacy":
        raise BinposeError("the legacy prior draws with scene.sample_camera_pose")
    poses = load_real_poses(prior.annotations) if prior.kind == "real" else None
    for _ in range(max_tries):
        wide = poses is None or (prior.wide_share > 0 and rng.random() < prior.wide_share)
        T = _draw_wide(rng, spec) if wide else _draw_real(rng, poses, spec)  # type: ignore[arg-type]
        if -T[2, 2] <= 0.0:  # the bin must face the scanner (tilt < 90 deg)
            continue
        if prior.accepts(T, spec, camera):
            return T
    raise BinposeError(
        f"no scanner pose of the {prior.kind} prior meets its constraints for the "
        f"{spec.name} bin in a {camera.width}x{camera.height} image after {max_tries} tries"
    )
