"""Renderer throughput and dataset generation time of the synthetic-cube benchmark.

    .venv/bin/python bench/bench_renderer.py [--images 60] [--repeats 3] [--size 256]
        [--gen-scale 0.05] [--full]

Part 1, single process, images per second at ``--size`` (best of ``--repeats`` passes
over the same Euler-sampled rotations, the methods interleaved in each pass):

- ``fast``: :class:`synthetic.render.CubeRenderer` as shipped: the ray-casting scene
  built once, the camera rays turned into the object frame per image, baked texture.
- ``rebuild`` (the baseline): rotate the vertices and build a new open3d scene for every
  image (:func:`synthetic.render.render_rebuild`), same shading.
- ``exact-texture``: the fast path, but the Voronoi cell found per pixel by a KD-tree
  query instead of the baked texel grid (shows what baking buys).

open3d uses all cores for the ray casts (``nthreads=0``); the shading is numpy.

Part 2, dataset generation (``python -m synthetic generate`` as a library call, PNGs
written, 1 and N worker processes): a scaled random set (``--gen-scale``) timed, and the
default 11,000 images extrapolated linearly from it (said so in the output); ``--full``
generates the whole default random set instead.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from synthetic.generate import GenerateSettings, generate_dataset
from synthetic.render import CubeRenderer, render_rebuild
from synthetic.sampling import sample_euler_xyz


def bench_render(n: int, repeats: int, size: int) -> dict[str, float]:
    rotations = sample_euler_xyz(np.random.default_rng(0), n)
    fast = CubeRenderer("voronoi", size)
    exact = CubeRenderer("voronoi", size, texture_lookup="exact")
    methods = {
        "fast": fast.render,
        "rebuild": lambda R: render_rebuild(fast, R),
        "exact-texture": exact.render,
    }
    for f in methods.values():  # warm-up (BVH build, allocator)
        f(rotations[0])
    best = dict.fromkeys(methods, float("inf"))
    cpu = dict.fromkeys(methods, float("inf"))
    for _ in range(repeats):
        for name, f in methods.items():
            t, c = time.perf_counter(), time.process_time()
            for R in rotations:
                f(R)
            best[name] = min(best[name], time.perf_counter() - t)
            cpu[name] = min(cpu[name], time.process_time() - c)
    same = max(
        int((fast.render(R) != render_rebuild(fast, R)).any(-1).sum()) for R in rotations[:10]
    )
    print(f"  (fast vs rebuild: at most {same} differing pixels per image in 10 images)")
    return {k: (n / v, 1000 * cpu[k] / n) for k, v in best.items()}


def _cpu_seconds() -> float:
    """CPU seconds of this process and its finished children (user + system)."""
    me, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def bench_generate(
    scale: float, size: int, workers: list[int]
) -> dict[int, tuple[int, float, float]]:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in workers:
            folder = Path(tmp) / f"w{w}"
            t, c = time.perf_counter(), _cpu_seconds()
            m = generate_dataset(
                folder,
                GenerateSettings("random", scale=scale, size=size),
                workers=w,
                progress=False,
                plot=False,
            )
            out[w] = (m["images"]["rendered_now"], time.perf_counter() - t, _cpu_seconds() - c)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--images", type=int, default=60, help="images per pass")
    ap.add_argument("--repeats", type=int, default=3, help="passes; the best is reported")
    ap.add_argument("--size", type=int, default=256, help="image side in pixels")
    ap.add_argument("--gen-scale", type=float, default=0.05, help="scale of the timed dataset")
    ap.add_argument("--full", action="store_true", help="generate the full random set instead")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    print(
        f"machine: {platform.processor() or platform.machine()}, {cores} cores; "
        f"load average {os.getloadavg()[0]:.1f} at start"
    )

    print(f"\nrender {args.size}x{args.size}, {args.images} images, best of {args.repeats}:")
    rates = bench_render(args.images, args.repeats, args.size)
    base = rates["rebuild"][0]
    for name, (r, cpu_ms) in rates.items():
        print(
            f"  {name:14s} {r:7.1f} img/s   {r / base:5.2f}x the rebuild baseline   "
            f"{cpu_ms:5.1f} CPU ms per image"
        )

    scale = 1.0 if args.full else args.gen_scale
    workers = sorted({1, cores})
    print(f"\ngenerate random, scale {scale}, {args.size}x{args.size} PNGs, workers {workers}:")
    res = bench_generate(scale, args.size, workers)
    for w, (n, secs, cpu) in res.items():
        full = secs * 11000 / n
        how = "measured" if args.full else f"extrapolated linearly from {n} images"
        print(
            f"  workers={w}: {n} images in {secs:6.1f} s = {n / secs:6.1f} img/s "
            f"({1000 * cpu / n:.1f} CPU ms per image); 11,000 images: {full / 60:5.1f} min ({how})"
        )
    print(f"\nload average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
