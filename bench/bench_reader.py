"""Reader throughput: scans per second for ``read_scan`` + validity-aware resize to the
network's 516x386, against a bare ``cv2.imread`` of the same EXR files (the baseline,
measured in the same run).

    .venv/bin/python bench/bench_reader.py [--scans 8] [--repeats 3]
        [--sizes 1032x772,2064x1544] [--target 516x386]

Data: scans written with ``binpose.scans.write_scan`` (a tilted plane about 1200 mm away
with noise, ~25 % invalid pixels, an 8-bit intensity image, an annotation with corners).
Each figure is the best of ``--repeats`` passes over all files, the methods interleaved
within each repeat (the page cache is warm, as in training with repeated epochs).
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from binpose._deps import import_cv2
from binpose.scans import read_scan, write_scan
from binpose.scans.stl import box_corners


def _resizer() -> tuple[str, Callable]:
    try:
        from binpose.data.resize import resize_points
    except ImportError:  # binpose.data not built: the reference's intended nearest resize
        cv2 = import_cv2()

        def nearest(scan, w, h):
            return cv2.resize(scan.xyz, (w, h), interpolation=cv2.INTER_NEAREST)

        return "cv2.INTER_NEAREST", nearest

    def area(scan, w, h):
        return resize_points(scan.xyz, scan.valid, w, h, scan.intensity)

    return "binpose.data.resize_points (valid-only area)", area


def make_scans(folder: Path, n: int, width: int, height: int, seed: int = 0) -> list[Path]:
    """Write ``n`` plausible scans of ``width`` x ``height``; returns annotation paths."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    f = 2362.0 * width / 2064.0
    paths = []
    for i in range(n):
        z = 1200.0 + 0.2 * (u - width / 2) + 0.1 * (v - height / 2)
        z = z + rng.normal(0.0, 0.5, size=z.shape)
        xyz = np.stack([(u - width / 2) * z / f, (v - height / 2) * z / f, z], axis=2)
        xyz = xyz.astype(np.float32)
        xyz[rng.random((height, width)) < 0.25] = 0.0
        gray = rng.integers(0, 256, size=(height, width), dtype=np.uint8)
        T = np.eye(4)
        T[:3, 3] = (10.0, -20.0, 1200.0)
        corners = box_corners(np.array([-300, -200, -42.0]), np.array([300, 200, 68.0]))
        paths.append(write_scan(folder, i, xyz, gray, T, corners + T[:3, 3]))
    return paths


def best_rates(
    fns: dict[str, tuple[Callable[[Path], object], list[Path]]], repeats: int
) -> tuple[dict[str, float], dict[str, float]]:
    """Best scans/second of each ``fn`` over its paths, by wall clock and by CPU time.

    Each repeat runs every method once in turn, so a change of machine load during the run
    affects the baseline and the measured methods alike. CPU time (``process_time``, all
    threads of this process) is the steadier figure on a shared machine.
    """
    wall = dict.fromkeys(fns, float("inf"))
    cpu = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for name, (fn, paths) in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for p in paths:
                fn(p)
            wall[name] = min(wall[name], time.perf_counter() - t0)
            cpu[name] = min(cpu[name], time.process_time() - c0)
    n = {name: len(paths) for name, (_, paths) in fns.items()}
    return ({k: n[k] / t for k, t in wall.items()}, {k: n[k] / t for k, t in cpu.items()})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scans", type=int, default=8, help="scans per size (default 8)")
    ap.add_argument("--repeats", type=int, default=3, help="passes; best is kept (default 3)")
    ap.add_argument("--sizes", default="1032x772,2064x1544", help="scan sizes WxH")
    ap.add_argument("--target", default="516x386", help="network input size WxH")
    args = ap.parse_args()
    cv2 = import_cv2()
    tw, th = (int(s) for s in args.target.split("x"))
    resize_name, resize = _resizer()
    flags = cv2.IMREAD_ANYCOLOR | cv2.IMREAD_ANYDEPTH
    print(
        f"# reader benchmark: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, OpenCV {cv2.__version__} ({cv2.getNumThreads()} threads), "
        f"resize: {resize_name}, target {tw}x{th}, {args.scans} scans, best of {args.repeats}"
    )
    print(f"# load average at start: {os.getloadavg()[0]:.1f}")
    print(
        "| scan size | clock | bare cv2.imread (scans/s) | read_scan (vs bare) "
        "| read_scan + resize (vs bare) |"
    )
    print("|---|---|---|---|---|")
    for size in args.sizes.split(","):
        w, h = (int(s) for s in size.split("x"))
        with tempfile.TemporaryDirectory() as tmp:
            paths = make_scans(Path(tmp) / "scene", args.scans, w, h)
            exrs = [p.with_name(p.stem + "_positions.exr") for p in paths]
            for p in exrs:  # warm the page cache
                p.read_bytes()
            by_clock = best_rates(
                {
                    "bare": (lambda p: cv2.imread(str(p), flags), exrs),
                    "read": (read_scan, paths),
                    "full": (lambda p: resize(read_scan(p), tw, th), paths),
                },
                args.repeats,
            )
            mb = sum(p.stat().st_size for p in exrs) / len(exrs) / 1e6
        for clock, r in zip(("wall", "cpu"), by_clock, strict=True):
            print(
                f"| {w}x{h} ({mb:.1f} MB EXR) | {clock} | {r['bare']:.2f} "
                f"| {r['read']:.2f} ({r['read'] / r['bare']:.2f}x) "
                f"| {r['full']:.2f} ({r['full'] / r['bare']:.2f}x) |"
            )
    print(f"# load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
