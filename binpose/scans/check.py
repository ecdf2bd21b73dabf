"""``binpose data check``: everything that would break training, found before training.

Per scan it checks (each problem names the file and, for annotations, the line):

- the annotation parses (16 finite numbers, bottom row (0, 0, 0, 1), eight ``x,y,z``
  corner lines or none);
- the rotation is orthonormal: ``max |R^T R - I| <= ORTHONORMAL_TOL`` (1e-3, i.e. scale or
  shear errors of about 0.1 %; text written with 6 significant digits is well inside);
  left-handed rotations (det = -1) are not problems, they are counted as det-fixed;
- the corners agree with the transform, within ``CORNER_TOL_MM`` (5 mm): when the scene
  has ``bin.stl``, the annotated corners must match the corners of the mesh's bounding box
  mapped by ``T`` (as a set, since the order of the 8 lines is not fixed); without a mesh,
  the corners mapped back into the bin frame must form a box aligned with the bin's axes
  that contains the bin frame's origin (every bin type of the dataset has its origin on
  the symmetry axis, inside the box). The original and the det-fixed transform are both
  tried, since which one the annotation tool used for a left-handed file is unknown;
- the positions EXR exists, is readable (not truncated), has 3 float channels and at
  least one valid pixel; an intensity image, if present, has the EXR's size.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from binpose.errors import ScanFormatError
from binpose.jsontypes import JsonDict
from binpose.scans.annotation import Annotation, read_annotation
from binpose.scans.discovery import Discovery, ScanEntry, SkippedFile, discover
from binpose.scans.exr import positions_to_valid, read_positions_exr
from binpose.scans.images import read_intensity_png
from binpose.scans.splits import make_splits
from binpose.scans.stl import box_corners, read_stl_bounds

__all__ = [
    "CORNER_TOL_MM",
    "ORTHONORMAL_TOL",
    "CheckReport",
    "Problem",
    "SceneSummary",
    "check_roots",
    "check_scan",
    "corners_problem",
]

ORTHONORMAL_TOL = 1e-3
CORNER_TOL_MM = 5.0
BIN_MESH_NAME = "bin.stl"

_LINE_RE = re.compile(r"^lines? (\d+)")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with one file (``line`` is 1-based, for annotations)."""

    path: Path
    message: str
    line: int | None = None

    @classmethod
    def from_error(cls, exc: ScanFormatError, fallback: Path) -> Problem:
        m = _LINE_RE.match(exc.message)
        return cls(
            path=exc.path or fallback, message=exc.message, line=int(m.group(1)) if m else None
        )

    def to_dict(self) -> JsonDict:
        return {"path": str(self.path), "line": self.line, "message": self.message}

    def __str__(self) -> str:
        where = f"{self.path}:{self.line}" if self.line is not None else str(self.path)
        return f"{where}: {self.message}"


@dataclass
class SceneSummary:
    root: Path
    scene: str
    scans: int
    synthetic: bool
    skipped: int = 0
    det_fixed: int = 0
    problems: int = 0


@dataclass
class CheckReport:
    """What :func:`check_roots` found. ``usable`` is True when there is no problem."""

    train_roots: list[Path]
    test_roots: list[Path]
    real_only: bool
    scenes: list[SceneSummary] = field(default_factory=list)
    skipped: list[SkippedFile] = field(default_factory=list)
    det_fixed: list[Path] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    real: int = 0
    synthetic: int = 0
    splits_all: dict[str, int] = field(default_factory=dict)
    splits_real_only: dict[str, int] = field(default_factory=dict)

    @property
    def scans(self) -> int:
        return self.real + self.synthetic

    @property
    def splits(self) -> dict[str, int]:
        """Split sizes for the mode asked for (``real_only`` or all data)."""
        return self.splits_real_only if self.real_only else self.splits_all

    @property
    def usable(self) -> bool:
        return not self.problems

    def to_dict(self) -> JsonDict:
        return {
            "usable": self.usable,
            "train_roots": [str(r) for r in self.train_roots],
            "test_roots": [str(r) for r in self.test_roots],
            "real_only": self.real_only,
            "scans": self.scans,
            "real": self.real,
            "synthetic": self.synthetic,
            "scenes": [
                {
                    "root": str(s.root),
                    "scene": s.scene,
                    "scans": s.scans,
                    "synthetic": s.synthetic,
                    "skipped": s.skipped,
                    "det_fixed": s.det_fixed,
                    "problems": s.problems,
                }
                for s in self.scenes
            ],
            "skipped": [{"path": str(s.path), "reason": s.reason} for s in self.skipped],
            "det_fixed": len(self.det_fixed),
            "det_fixed_paths": [str(p) for p in self.det_fixed],
            "problems": [p.to_dict() for p in self.problems],
            "splits": dict(self.splits),
            "splits_all": dict(self.splits_all),
            "splits_real_only": dict(self.splits_real_only),
        }


def _match_distance(a: np.ndarray, b: np.ndarray) -> tuple[float, int]:
    """Worst nearest-neighbour distance between two (8, 3) point sets, both ways, and the
    row of ``a`` that is worst (or -1 when the worst is a point of ``b``)."""
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    ab, ba = d.min(axis=1), d.min(axis=0)
    if ab.max() >= ba.max():
        return float(ab.max()), int(ab.argmax())
    return float(ba.max()), -1


def _box_deviation(corners_bin: np.ndarray) -> tuple[float, int, str | None]:
    """How far (8, 3) bin-frame corners are from forming an axis-aligned box with the
    origin inside: ``(worst mm, worst row, message or None)``."""
    span = corners_bin.max(axis=0) - corners_bin.min(axis=0)
    if np.any(span <= CORNER_TOL_MM):
        return float("inf"), 0, "corners do not span a box (an extent is below 5 mm)"
    # Per axis, split the 8 values at the midpoint and take each half's median as that
    # face's level, so that one misplaced corner is blamed, not its neighbours.
    mid = (corners_bin.max(axis=0) + corners_bin.min(axis=0)) / 2
    bits = corners_bin > mid  # (8, 3)
    lo = np.array([np.median(corners_bin[~bits[:, k], k]) for k in range(3)])
    hi = np.array([np.median(corners_bin[bits[:, k], k]) for k in range(3)])
    dev = np.abs(corners_bin - np.where(bits, hi, lo))  # (8, 3)
    worst = dev.max(axis=1)
    codes = bits @ np.array([1, 2, 4])
    if worst.max() <= CORNER_TOL_MM and len(set(codes.tolist())) != 8:
        return float("inf"), 0, "corners repeat a box corner instead of giving all 8"
    if np.any(lo > CORNER_TOL_MM) or np.any(hi < -CORNER_TOL_MM):
        return (
            float("inf"),
            0,
            (
                "the box of the corners does not contain the bin frame's origin "
                f"(box {np.round(lo, 1).tolist()} .. {np.round(hi, 1).tolist()} mm in the bin "
                "frame): corners and translation disagree"
            ),
        )
    return float(worst.max()), int(worst.argmax()), None


def corners_problem(ann: Annotation, bounds: tuple[np.ndarray, np.ndarray] | None) -> str | None:
    """Why the annotated corners disagree with the transform, or None when they agree.

    Args:
        ann: an annotation with (8, 3) camera-frame corners (mm).
        bounds: ``(lo, hi)`` (3,) mm bounds of the bin mesh in the bin frame, or None.
    """
    if ann.corners is None:
        raise ValueError(f"{ann.path}: the annotation has no corners to check")
    results: list[tuple[float, int, str | None]] = []
    for T in (ann.T_cam_bin_original, ann.T_cam_bin):
        R, t = T[:3, :3], T[:3, 3]
        if bounds is not None:
            model = box_corners(*bounds) @ R.T + t
            results.append((*_match_distance(ann.corners, model), None))
        else:
            results.append(_box_deviation((ann.corners - t) @ R))  # R^T (c - t)
    if any(msg is None and dist <= CORNER_TOL_MM for dist, _, msg in results):
        return None
    measured = [r for r in results if r[2] is None]
    if not measured:
        return f"corners disagree with the transform: {results[0][2]}"
    dist, row, _ = min(measured)
    where = f"the corner on line {row + 3}" if row >= 0 else "a box corner"
    if bounds is not None:
        ref = "the bounding box of bin.stl mapped by T"
    else:
        ref = "a box aligned with the bin axes of T"
    return (
        f"corners disagree with the transform: {where} is {dist:.1f} mm from {ref} "
        f"(tolerance {CORNER_TOL_MM:g} mm)"
    )


def check_scan(
    entry: ScanEntry, bounds: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[list[Problem], bool]:
    """Check one scan; returns ``(problems, det_fixed)``. Never raises for bad files."""
    problems: list[Problem] = []
    det_fixed = False
    try:
        ann = read_annotation(entry.txt_path)
    except ScanFormatError as exc:
        problems.append(Problem.from_error(exc, entry.txt_path))
        ann = None
    if ann is not None:
        det_fixed = ann.det_fixed
        R = ann.T_cam_bin_original[:3, :3]
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        if err > ORTHONORMAL_TOL:
            problems.append(
                Problem(
                    entry.txt_path,
                    f"line 1: rotation is not orthonormal (max |R^T R - I| = {err:.3g}, "
                    f"tolerance {ORTHONORMAL_TOL:g})",
                    line=1,
                )
            )
        elif ann.corners is not None:
            msg = corners_problem(ann, bounds)
            if msg is not None:
                problems.append(Problem(entry.txt_path, f"lines 3-10: {msg}", line=3))
    xyz = None
    try:
        xyz, valid = positions_to_valid(read_positions_exr(entry.positions_path))
    except ScanFormatError as exc:
        problems.append(Problem.from_error(exc, entry.positions_path))
    if xyz is not None:
        if not valid.any():
            problems.append(
                Problem(entry.positions_path, "all pixels invalid (the scan has no measurement)")
            )
        if entry.intensity_path is not None:
            try:
                gray = read_intensity_png(entry.intensity_path)
                if gray.shape != xyz.shape[:2]:
                    problems.append(
                        Problem(
                            entry.intensity_path,
                            f"intensity is {gray.shape[1]}x{gray.shape[0]} but the positions "
                            f"are {xyz.shape[1]}x{xyz.shape[0]} (width x height)",
                        )
                    )
            except ScanFormatError as exc:
                problems.append(Problem.from_error(exc, entry.intensity_path))
    return problems, det_fixed


def check_roots(
    train_roots: Path | str | list[Path | str],
    test_roots: Path | str | list[Path | str] | tuple[()] = (),
    real_only: bool = False,
    progress: bool | None = False,
) -> CheckReport:
    """Check dataset roots (see the module docstring for what is checked).

    Args:
        train_roots: roots split by index into train/val.
        test_roots: roots used whole for testing.
        real_only: report split sizes without synthetic scenes as ``splits``.
        progress: a tqdm bar on stderr; None = only when stderr is a terminal.

    Raises:
        DataRootError: a root that does not exist (usage error, not a problem found).
    """
    train = (
        [Path(train_roots)]
        if isinstance(train_roots, (str, Path))
        else list(map(Path, train_roots))
    )
    test = (
        [Path(test_roots)] if isinstance(test_roots, (str, Path)) else list(map(Path, test_roots))
    )
    discoveries: dict[Path, Discovery] = {r: discover(r) for r in [*train, *test]}
    report = CheckReport(train_roots=train, test_roots=test, real_only=real_only)
    report.splits_all = make_splits(train, test, False, discoveries=discoveries).sizes()
    report.splits_real_only = make_splits(train, test, True, discoveries=discoveries).sizes()

    from tqdm import tqdm

    work: list[tuple[ScanEntry, SceneSummary]] = []
    for root, d in discoveries.items():
        report.skipped.extend(d.skipped)
        if not d.entries:
            report.problems.append(
                Problem(root, "no annotated scans found (expected <root>/<scene>/scan_NNN.txt)")
            )
        counts = d.scene_counts()
        synthetic = d.synthetic_scenes()
        by_scene = {}
        for scene in d.scenes:
            n_skipped = sum(1 for s in d.skipped if s.path.parent == root / scene)
            summary = SceneSummary(root, scene, counts[scene], scene in synthetic, n_skipped)
            by_scene[scene] = summary
            report.scenes.append(summary)
        for e in d.entries:
            work.append((e, by_scene[e.scene]))

    mesh_bounds: dict[Path, tuple[np.ndarray, np.ndarray] | None] = {}
    bar = tqdm(
        work,
        desc="checking scans",
        unit="scan",
        leave=False,
        disable=None if progress is None else not progress,
    )
    for entry, summary in bar:
        scene_dir = entry.scene_dir
        if scene_dir not in mesh_bounds:
            mesh = scene_dir / BIN_MESH_NAME
            mesh_bounds[scene_dir] = None
            if mesh.is_file():
                try:
                    mesh_bounds[scene_dir] = read_stl_bounds(mesh)
                except ScanFormatError as exc:
                    report.problems.append(Problem.from_error(exc, mesh))
        try:
            problems, fixed = check_scan(entry, mesh_bounds[scene_dir])
        except (OSError, ValueError) as exc:  # anything unforeseen still becomes a report line
            problems, fixed = [Problem(entry.txt_path, f"cannot check this scan ({exc})")], False
        report.problems.extend(problems)
        summary.problems += len(problems)
        if fixed:
            report.det_fixed.append(entry.txt_path)
            summary.det_fixed += 1
        if entry.synthetic:
            report.synthetic += 1
        else:
            report.real += 1
    return report
