"""Helpers of the viz tests: a small real-format dataset on disk and an .rrd reader.

The dataset is written with binpose's own writer (``binpose.scans.write_scan``) and holds
the cases a review must show: a plain annotation, a left-handed one (det fix), corners
that disagree with the transform, a scene with ``bin.stl``, an all-invalid scan and a
synthetic scene; ``prediction_scan_NNN.txt`` files give one far-off prediction.
Recordings are read back with rerun's own reader (``rerun.chunk.RrdReader``).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from testkit import GREY_BOX, bin_pose, corners_for, rot, write_binary_stl

from binpose.scans import write_prediction, write_scan

H, W = 24, 32


def pose(yaw_deg: float, tilt_deg: float = 10.0, t=(20.0, -15.0, 1200.0)) -> np.ndarray:
    """A bin facing the camera (z towards it), at ``t`` mm: (4, 4) T_cam_bin."""
    return bin_pose(yaw_deg, tilt_deg, t)


def scan_arrays(T: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) float32 points (mm) of the bin's rim plane seen at T, with a few invalid
    pixels, and an (H, W) gray image in [0, 1]."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(-300, 300, W), np.linspace(-200, 200, H))
    local = np.stack([u, v, np.full_like(u, 68.0)], axis=-1)
    xyz = (local @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    xyz += rng.normal(scale=0.5, size=xyz.shape).astype(np.float32)
    xyz[:2, :5] = 0.0  # invalid pixels
    gray = rng.uniform(0.1, 0.9, size=(H, W)).astype(np.float32)
    return xyz, gray


@dataclass
class ReviewData:
    """The written dataset: root, annotation paths in discovery order, expectations."""

    root: Path
    paths: list[Path]
    predictions: dict[Path, np.ndarray]  # annotation path -> predicted (4, 4)
    wrong_corners: Path
    left_handed: Path
    all_invalid: Path
    far_prediction: Path


class Rrd:
    """A recording read back with ``rerun.chunk.RrdReader``: per entity, per step values."""

    def __init__(self, path: Path) -> None:
        from rerun.chunk import RrdReader

        reader = RrdReader(path)
        self.recordings = reader.recordings()
        self.blueprints = reader.blueprints()
        self.chunks = [c for r in self.recordings for c in reader.stream(store=r)]
        self.entities = {c.entity_path for c in self.chunks}
        self.blueprint_rows: dict[str, Any] = {}  # blueprint component -> values
        for bp in self.blueprints:
            for c in reader.stream(store=bp):
                rb = c.to_record_batch()
                for name in rb.schema.names:
                    if ":" in name:
                        self.blueprint_rows.setdefault(name, []).extend(
                            v for v in rb.column(name).to_pylist() if v is not None
                        )

    def views(self) -> set[tuple[str, str]]:
        """(view class, space origin) of every view in the blueprint."""
        classes = self.blueprint_rows.get("ViewBlueprint:class_identifier", [])
        origins = self.blueprint_rows.get("ViewBlueprint:space_origin", [])
        return {(c[0], o[0]) for c, o in zip(classes, origins, strict=True)}

    def static(self, entity: str) -> dict[str, Any]:
        """Component -> value of the static rows of ``entity``."""
        out: dict[str, Any] = {}
        for c in self.chunks:
            if c.entity_path == entity and c.is_static:
                rb = c.to_record_batch()
                for name in rb.schema.names:
                    if ":" in name:
                        out[name] = rb.column(name).to_pylist()[-1]
        return out

    def steps(self, entity: str, component: str, timeline: str = "scan") -> dict[int, Any]:
        """Step -> value of ``component`` logged at ``entity`` (None rows skipped)."""
        out: dict[int, Any] = {}
        counts: dict[int, int] = defaultdict(int)
        for c in self.chunks:
            if c.entity_path != entity or c.is_static or timeline not in c.timeline_names:
                continue
            rb = c.to_record_batch()
            if component not in rb.schema.names:
                continue
            for t, v in zip(
                rb.column(timeline).to_pylist(), rb.column(component).to_pylist(), strict=True
            ):
                if v is not None:
                    out[int(t)] = v
                    counts[int(t)] += 1
        self.last_counts = dict(counts)
        return out


def make_review_data(tmp_path: Path) -> ReviewData:
    """Write the dataset under ``tmp_path / "data"`` (see the module docstring)."""
    root = tmp_path / "data"
    paths: list[Path] = []
    preds: dict[Path, np.ndarray] = {}

    def add(scene: str, i: int, T: np.ndarray, *, corners=True, invalid=False, synthetic=False,
            pred_delta_deg: float = 4.0, T_file: np.ndarray | None = None) -> Path:  # fmt: skip
        T_file = T if T_file is None else T_file
        xyz, gray = scan_arrays(T, seed=len(paths))
        if invalid:
            xyz[:] = 0.0
        c = corners_for(T_file) if corners else None
        p = write_scan(root / scene, i, xyz, gray, T_file, c, synthetic=synthetic)
        T_pred = T.copy()
        T_pred[:3, :3] = T[:3, :3] @ rot("y", pred_delta_deg)
        T_pred[:3, 3] += (3.0, -4.0, 12.0)
        write_prediction(p, T_pred)
        preds[p] = T_pred
        paths.append(p)
        return p

    add("a_real", 0, pose(10))
    left_T = pose(40)
    left_file = left_T.copy()
    left_file[:3, 1] *= -1  # as an annotator wrote it: det = -1
    left = add("a_real", 1, left_T, T_file=left_file)
    wrong_T = pose(-30)
    wrong = add("a_real", 2, wrong_T)
    text = wrong.read_text().splitlines()
    x, y, z = (float(v) for v in text[2].split(","))
    text[2] = f"{x + 40.0},{y},{z}"  # one corner 40 mm off
    wrong.write_text("\n".join(text) + "\n")
    far = add("a_real", 3, pose(75), pred_delta_deg=70.0)
    (root / "b_stl").mkdir(parents=True)
    write_binary_stl(root / "b_stl" / "bin.stl", *GREY_BOX)
    add("b_stl", 0, pose(120, t=(-40.0, 30.0, 1350.0)))
    invalid = add("b_stl", 1, pose(0), invalid=True)
    add("c_synth", 0, pose(200), corners=False, synthetic=True)
    return ReviewData(root, paths, preds, wrong, left, invalid, far)
