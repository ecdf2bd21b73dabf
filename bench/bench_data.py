"""binpose.data: speed of the validity-aware resize and of the input path, and the flying
points a plain resize makes, against a plain ``cv2.resize(INTER_AREA)`` of the same array
(the reference code's actual behaviour), measured in the same run.

    .venv/bin/python bench/bench_data.py [--repeats 5] [--source 2064x1544]
        [--targets 516x386,258x193]

Data: a full-resolution structured scan in memory: a floor at 1500 mm, a box (the bin's
stand-in) whose top is at 1150 mm, a projector shadow beside it and 25 % random dropouts
(pinhole with the reference intrinsics). Each timing is the best of ``--repeats`` calls,
as wall time and as this process's CPU time (all threads; less sensitive to other load on
a shared machine).
"Flying points" are valid output cells whose depth is more than 5 mm away from both
surfaces (the scene has only those two depths).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import numpy as np

from binpose._deps import import_cv2
from binpose.data import AugmentConfig, InputSpec, augment_sample, points_to_input, prepare_input
from binpose.data.resize import resize_points
from binpose.scans.types import Scan


def make_scan(width: int, height: int, seed: int = 0) -> Scan:
    rng = np.random.default_rng(seed)
    f = 2362.0 * width / 2064.0
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    z = np.full((height, width), 1500.0, np.float32)
    box = (np.abs(u - width * 0.5) < width * 0.2) & (np.abs(v - height * 0.5) < height * 0.22)
    z[box] = 1150.0
    shadow = (u > width * 0.7) & (u < width * 0.74) & (np.abs(v - height * 0.5) < height * 0.22)
    z = z + rng.normal(0, 0.5, z.shape).astype(np.float32)
    xyz = np.stack([(u - width / 2) * z / f, (v - height / 2) * z / f, z], axis=2)
    valid = ~shadow & (rng.random((height, width)) > 0.25)
    xyz[~valid] = 0.0
    intensity = rng.uniform(0.2, 0.9, (height, width)).astype(np.float32)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.0, 0.0, 1150.0]
    return Scan(path="bench/scan_000.txt", xyz=xyz, valid=valid, intensity=intensity, T_cam_bin=T)


def best_of(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """(best wall seconds, best CPU seconds of this process, all threads) over ``repeats``."""
    fn()  # warm-up
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def flying(z: np.ndarray, valid: np.ndarray) -> int:
    off = np.minimum(np.abs(z - 1150.0), np.abs(z - 1500.0))
    return int(np.count_nonzero(valid & (off > 5.0)))


def bench_target(scan: Scan, w: int, h: int, repeats: int) -> None:
    cv2 = import_cv2()
    spec = InputSpec(w, h, "xyzi", (0, 0, 1300, 0.5), (200, 150, 150, 0.2))
    pts = resize_points(scan.xyz, scan.valid, w, h, scan.intensity)
    R, t = np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1150.0])
    rng = np.random.default_rng(0)

    def plain() -> object:
        return cv2.resize(scan.xyz, (w, h), interpolation=cv2.INTER_AREA)

    def ours(**kw: object) -> Callable[[], object]:
        return lambda: resize_points(scan.xyz, scan.valid, w, h, **kw)

    def augmented() -> object:
        sample = augment_sample(*pts, R, t, rng, AugmentConfig())
        return points_to_input(sample.xyz, sample.valid, sample.intensity, spec)

    steps: list[tuple[str, Callable[[], object]]] = [
        ("cv2.resize INTER_AREA of xyz (baseline: the reference)", plain),
        ("resize_points area + depth-spread guard (default)", ours()),
        ("resize_points area, no guard", ours(max_depth_spread_mm=None)),
        ("resize_points nearest", ours(method="nearest")),
        ("resize_points default, with intensity", ours(intensity=scan.intensity)),
        ("prepare_input, xyzi (resize + normalise)", lambda: prepare_input(scan, spec)),
        ("per sample: points_to_input on cached arrays", lambda: points_to_input(*pts, spec)),
        ("per sample: augment_sample + points_to_input", augmented),
    ]
    times = [(label, best_of(fn, repeats)) for label, fn in steps]
    base_wall, base_cpu = times[0][1]
    print(f"\n## {scan.width}x{scan.height} -> {w}x{h}\n")
    print("| step | wall ms | x baseline | CPU ms | x baseline |")
    print("|---|---:|---:|---:|---:|")
    for label, (wall, cpu) in times:
        print(
            f"| {label} | {wall * 1e3:.2f} | {wall / base_wall:.2f} "
            f"| {cpu * 1e3:.2f} | {cpu / max(base_cpu, 1e-9):.2f} |"
        )

    naive = plain()
    naive_valid = cv2.resize(scan.valid.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    unguarded = resize_points(scan.xyz, scan.valid, w, h, max_depth_spread_mm=None)
    default = resize_points(scan.xyz, scan.valid, w, h)
    print(
        f"\nflying points (valid cells > 5 mm off both surfaces), of {w * h} cells: "
        f"plain INTER_AREA {flying(naive[..., 2], naive_valid > 0)}, "
        f"valid-only mean without guard {flying(unguarded.xyz[..., 2], unguarded.valid)}, "
        f"default {flying(default.xyz[..., 2], default.valid)}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeats", type=int, default=5, help="timed calls per figure (default 5)")
    ap.add_argument("--source", default="2064x1544", help="scan size WxH (default 2064x1544)")
    ap.add_argument(
        "--targets", default="516x386,258x193", help="network sizes WxH, comma separated"
    )
    args = ap.parse_args()
    cv2 = import_cv2()
    sw, sh = (int(s) for s in args.source.split("x"))
    scan = make_scan(sw, sh)
    print(
        f"# {platform.machine()}, {os.cpu_count()} CPUs, OpenCV {cv2.__version__} "
        f"({cv2.getNumThreads()} threads), numpy {np.__version__}"
    )
    print(f"source {sw}x{sh}, {scan.valid.mean():.0%} valid; best of {args.repeats} calls")
    for target in args.targets.split(","):
        w, h = (int(s) for s in target.split("x"))
        bench_target(scan, w, h, args.repeats)


if __name__ == "__main__":
    main()
