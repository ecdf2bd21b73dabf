"""Scanner simulator throughput: scans per second, against the bare camera ray cast.

For each image size, one cluttered scene (a grey box with a pallet, boxes, a second bin,
items) is prepared for ray casting once, and the same scanner poses are timed three ways:

- ``cast``: the bare camera ray cast (open3d, one ray per pixel): the baseline;
- ``simulate``: the full scanner model (camera cast + projector visibility with shadow
  rays + dropouts + noise + intensity): ``simulate_scan``;
- ``simulate+write``: the above plus writing the scan in the dataset format
  (positions EXR, intensity PNG, annotation with corners: ``binpose.scans.write_scan``).

Ratios are to the baseline measured in the same run, so they hold across machines better
than the absolute figures. Usage:

    .venv/bin/python bench/bench_simulator.py [--poses 4] [--rounds 3] [--sizes 1032x772 ...]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from binpose._deps import import_open3d
from binpose.scans import write_scan
from data_tools.simulator import (
    REFERENCE_CAMERA,
    RayScene,
    ScannerModel,
    bin_corners,
    build_scene,
    cast_camera_rays,
    sample_bin_spec,
    sample_camera_pose,
    simulate_scan,
)


def bench_size(ray_scene, scene, cam, poses, out_dir: Path, rounds: int) -> dict[str, float]:
    """Seconds per scan of the three variants at one image size.

    The variants are timed interleaved (pose by pose, round by round) so that load from
    other processes hits all three alike; per pose the best of ``rounds`` counts (the
    ``timeit`` convention: the minimum is the run least disturbed), and the per-scan
    figure is the mean of those over the poses.
    """
    scanner = ScannerModel()
    rng = np.random.default_rng(1)
    corners_bin = bin_corners(scene.spec)
    valid: list[float] = []
    counter = iter(range(10**6))

    def cast(T):
        cast_camera_rays(ray_scene, T, cam)

    def sim(T):
        s = simulate_scan(ray_scene, T, cam, scanner, rng)
        valid.append(float(s.valid.mean()))

    def sim_write(T):
        s = simulate_scan(ray_scene, T, cam, scanner, rng)
        T_cam_bin = T @ scene.T_world_bin
        corners = corners_bin @ T_cam_bin[:3, :3].T + T_cam_bin[:3, 3]
        write_scan(out_dir, next(counter) % 1000, s.xyz, s.intensity, T_cam_bin, corners)

    variants = {"cast": cast, "simulate": sim, "simulate+write": sim_write}
    sim_write(poses[0])  # warm-up: caches the ray directions, loads OpenCV
    best = {k: [float("inf")] * len(poses) for k in variants}
    for _ in range(rounds):
        for i, T in enumerate(poses):
            for name, fn in variants.items():
                t0 = time.perf_counter()
                fn(T)
                best[name][i] = min(best[name][i], time.perf_counter() - t0)
    out = {k: float(np.mean(v)) for k, v in best.items()}
    out["valid"] = float(np.mean(valid))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--poses", type=int, default=4, help="scanner poses per size (default: 4)")
    ap.add_argument("--rounds", type=int, default=3, help="timings per pose (default: 3)")
    ap.add_argument(
        "--sizes",
        nargs="+",
        default=["516x386", "1032x772", "2064x1544"],
        help="image sizes WxH (default: 516x386 1032x772 2064x1544)",
    )
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import_open3d()  # load it before timing anything
    rng = np.random.default_rng(args.seed)
    spec = sample_bin_spec(rng, "grey_box", jitter=0.0)
    scene = build_scene(rng, spec, pallet_prob=1.0, second_bin_prob=1.0, items_prob=1.0)
    t0 = time.perf_counter()
    ray_scene = RayScene(scene.objects)
    build_ms = (time.perf_counter() - t0) * 1e3
    n_tri = sum(len(o.mesh.triangles) for o in scene.objects)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"# simulator benchmark: {os.cpu_count()} CPUs (load average {load:.1f} at start), "
        f"{n_tri} triangles in the scene,"
    )
    print(
        f"# scene prepared for ray casting in {build_ms:.1f} ms; {args.poses} poses, "
        f"best of {args.rounds} rounds per pose"
    )
    print()
    print("| size | cast (baseline) | simulate | simulate+write | simulate / cast | "
          "simulate+write / cast | valid share |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            w, h = (int(v) for v in size.lower().split("x"))
            cam = REFERENCE_CAMERA.scaled(w, h)
            poses = [sample_camera_pose(rng, scene, cam) for _ in range(args.poses)]
            r = bench_size(ray_scene, scene, cam, poses, Path(tmp) / size, args.rounds)
            c, si, fu = r["cast"], r["simulate"], r["simulate+write"]
            print(
                f"| {w}x{h} | {1 / c:.2f} scans/s ({c * 1e3:.0f} ms) "
                f"| {1 / si:.2f} scans/s ({si * 1e3:.0f} ms) "
                f"| {1 / fu:.2f} scans/s ({fu * 1e3:.0f} ms) "
                f"| {si / c:.2f}x | {fu / c:.2f}x | {r['valid']:.2f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
