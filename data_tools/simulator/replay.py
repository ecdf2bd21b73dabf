"""A root rendered at the real dataset's annotated poses: the real cells' geometry, simulated.

:func:`simulate_at_real_poses` writes one scene folder per real PhoXi scene of a split of
``../shared/real-annotations`` (:func:`~data_tools.simulator.prior.load_real_poses`): the
scene's bin class exactly as the table gives it (no size jitter), clutter drawn as in any
simulated scene, and one scan at each annotated pose of that scene (``T_cam_bin`` as
annotated, det +1). The ``test`` split is for **measurement only** (the held-out root "at
the real test poses" of ``bench/bench_conditions.py``): never train or tune on it.

The annotations are clean (no left-handed or ``_bad`` files): the loader's handling of those
is exercised by the other roots.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from binpose.errors import BinposeError
from binpose.scans import write_scan

from .bins import BIN_CLASSES, bin_corners, write_bin_stl
from .dataset import SceneSummary, SimulationSummary, _prepare_root
from .prior import load_real_poses
from .scanner import REFERENCE_CAMERA, RayScene, ScannerModel, simulate_scan
from .scene import SceneVariety, build_scene

__all__ = ["simulate_at_real_poses"]


def simulate_at_real_poses(
    out: str | Path,
    *,
    split: str = "test",
    width: int = 258,
    height: int = 193,
    seed: int = 0,
    scanner: ScannerModel | None = None,
    variety: SceneVariety | None = None,
    annotations: str | Path | None = None,
    max_scenes: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> SimulationSummary:
    """Write a root whose scans sit at the real annotated poses of ``split``.

    Args:
        out: the dataset root to create (empty or new unless ``overwrite``).
        split: ``test`` (measurement) or ``train_val``.
        width, height: image size; the PhoXi camera (2064 x 1544, f = 2362) scaled to it.
        seed: seeds the clutter and the scanner noise (scene ``i`` draws from child ``i``).
        scanner: the scanner physics (default :class:`ScannerModel` ()).
        variety: full bins, pads, walls, dark bins (default none).
        annotations: the annotations folder (default ``../shared/real-annotations``).
        max_scenes: at most this many scenes (in sorted order), for a quick root.
        overwrite: replace the simulator's scene folders in a non-empty ``out``.
        progress: a tqdm progress bar.

    Returns:
        The :class:`~data_tools.simulator.dataset.SimulationSummary`.

    Raises:
        BinposeError: the annotations are missing, or an argument is unusable.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    poses = load_real_poses(None if annotations is None else str(annotations), split)
    by_scene: dict[str, list[int]] = defaultdict(list)
    for i, scene_name in enumerate(poses.scene):
        by_scene[scene_name].append(i)
    names = sorted(by_scene)[:max_scenes]
    all_T = poses.transforms()
    if int(width) < 8 or int(height) < 6:
        raise BinposeError(f"image size must be at least 8x6, got {width}x{height}")
    camera = REFERENCE_CAMERA.scaled(int(width), int(height))
    scanner = scanner or ScannerModel()
    out = Path(out)
    _prepare_root(out, overwrite)
    children = np.random.SeedSequence(int(seed)).spawn(len(names))
    summaries: list[SceneSummary] = []
    total = sum(len(by_scene[n]) for n in names)
    with tqdm(
        total=total, desc="simulating at real poses", unit="scan", disable=not progress
    ) as bar:
        for k, name in enumerate(names):
            rng = np.random.default_rng(children[k])
            cls = poses.bin_class[by_scene[name][0]]
            spec = BIN_CLASSES[cls]
            scene = build_scene(rng, spec, variety=variety)
            ray_scene = RayScene(scene.objects)
            scene_dir = out / f"sim{k:03d}_{cls}"
            scene_dir.mkdir(parents=True, exist_ok=True)
            write_bin_stl(scene.bin_mesh, scene_dir / "bin.stl")
            summary = SceneSummary(dir=scene_dir, bin=spec, synthetic=False, full=scene.full)
            valid = 0.0
            corners_bin = bin_corners(spec)
            for j, i in enumerate(by_scene[name]):
                T_cam_bin = all_T[i]
                T_cam_world = T_cam_bin @ np.linalg.inv(scene.T_world_bin)
                sim = simulate_scan(ray_scene, T_cam_world, camera, scanner, rng)
                corners = corners_bin @ T_cam_bin[:3, :3].T + T_cam_bin[:3, 3]
                path = write_scan(scene_dir, j, sim.xyz, sim.intensity, T_cam_bin, corners)
                summary.scans.append(path)
                summary.poses.append(T_cam_bin)
                valid += float(sim.valid.mean())
                bar.update(1)
            summary.valid_fraction = valid / max(len(summary.scans), 1)
            (scene_dir / "source_scene.name").write_text(name + "\n")
            summaries.append(summary)
    return SimulationSummary(
        root=out,
        width=int(width),
        height=int(height),
        seed=int(seed),
        scenes=summaries,
        left_handed=[],
        bad=[],
        seconds=time.perf_counter() - t0,
    )
