"""Would ICP starts on a grid of translations reach the bins the refinement misses?

A probe for issue 23's far, steep and partial failures. There the network's translation is
150-650 mm off, and ICP started from it never reaches the bin. For every scan that a
``bench/bench_conditions.py`` JSON lists as not < 2 deg, this script runs binpose's ICP
(:class:`binpose.refine.icp.IcpProblem`, the default :class:`IcpConfig`) from the network's
rotation with its translation moved on a grid in the camera's x and y (``--step`` mm,
``--reach`` mm either way; 25 starts by default). It verifies each result
(:meth:`binpose.refine.context.RefineContext.verify`) and prints:

- the best-scoring result and its error;
- how many starts reached the annotated pose (< 2 deg and < 10 mm);
- the seconds per scan.

It is a question for the next design, not binpose's refinement. Usage, on the validation
roots of other seeds, never a condition root::

    .venv/bin/python bench/bench_conditions.py --checkpoint pretrained --data data/val-conditions \\
        --roots cond-partial cond-near cond-far cond-steep --out /tmp/val.md
    .venv/bin/python bench/probe_translation_starts.py /tmp/val.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from binpose.pose import Pose
from binpose.predictor import Predictor
from binpose.refine.icp import IcpConfig, IcpProblem
from binpose.scans import read_annotation, read_scan


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("results", type=Path, help="a bench_conditions.py JSON (its per_scan lists)")
    ap.add_argument("--checkpoint", default="pretrained")
    ap.add_argument("--step", type=float, default=150.0, help="grid step, mm")
    ap.add_argument("--reach", type=float, default=300.0, help="grid half-width, mm")
    args = ap.parse_args(argv)
    predictor = Predictor.from_checkpoint(args.checkpoint)
    rows = json.loads(args.results.read_text(encoding="utf-8"))
    misses = [
        s["path"] for r in rows.values() for s in r["per_scan"] if not (s.get("rot") or 99.0) < 2.0
    ]
    offsets = np.arange(-args.reach, args.reach + 1e-6, args.step)
    reached_any = 0
    for path in misses:
        t0 = time.perf_counter()
        scan = read_scan(path)
        truth = read_annotation(path).pose(symmetry=predictor.symmetry)
        net = predictor.predict(scan, refine="none")
        model = predictor.bin_model_for(scan)
        context = predictor.context_for(scan, model)
        starts = []
        for dx in offsets:
            for dy in offsets:
                T = net.T_cam_bin.copy()
                T[0, 3] += dx
                T[1, 3] += dy
                starts.append(T)
        problem = IcpProblem(scan.xyz[scan.valid], starts, model, IcpConfig())
        results = []
        for start in starts:
            T, _ = problem.run(start)
            err = Pose.from_transform(T, "grid").errors_to(truth)
            results.append((context.verify(T).score, err.rotation_deg, err.translation_mm))
        score, rot, trans = max(results)
        reached = sum(1 for _, r, t in results if r < 2.0 and t < 10.0)
        reached_any += reached > 0
        e0 = net.errors_to(truth)
        print(
            f"{path}: network {e0.rotation_deg:.1f} deg {e0.translation_mm:.0f} mm | best score "
            f"{score:.2f} at {rot:.1f} deg {trans:.0f} mm | {reached} of {len(starts)} starts "
            f"reach the pose | {time.perf_counter() - t0:.1f} s"
        )
    print(f"\n{reached_any} of {len(misses)} missed scans reached from some grid start")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
