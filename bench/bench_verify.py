"""Refinement with hypotheses + verification against today's ICP, accuracy and time.

    .venv/bin/python bench/bench_verify.py --data data/recipe/test --timing-data data/recipe/test516

Both sides start from the shipped model's network pose of each scan (one forward pass,
shared) and get the same scan points and bin model:

- **baseline, today's ICP**: :func:`baseline_icp.refine_pose_icp` (the network's pose and
  its symmetric twin, kept by ICP's own fit cost; what ``--refine icp`` did before);
- **hypotheses + verification**: :func:`binpose.refine.refine_and_select` (the twin and the
  90-degree turns too, the best-verified candidate kept) and the calibrated confidence of
  the pose it keeps (what ``--refine icp`` does now, verification included).

Per root: share of scans < 2 and < 5 degrees, median error, mean ms per scan of each side
and the ratio, and for the new side the share of poses verified and the share of those
< 5 degrees. The issue's targets: >= 97 % < 2 deg after refinement; >= 99.5 % of the
verified < 5 deg with >= 90 % verified (on the held-out root), and <= 1.5 s per scan at
516 x 386 on 2 cores. Writes the page to --out (default docs/bench/verify.md).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np


def run_root(predictor, root: Path, limit: int | None) -> dict:
    from baseline_icp import refine_pose_icp

    from binpose.evaluation.evaluate import select_entries
    from binpose.metrics import rotation_error_deg
    from binpose.refine.select import refine_and_select
    from binpose.scans import read_scan

    entries = select_entries(root)[:limit]
    rows = []
    for i, e in enumerate(entries):
        scan = read_scan(e.txt_path)
        pose = predictor.predict(scan, refine="none")
        model = predictor.bin_model_for(scan)
        G = scan.T_cam_bin

        def err(T: np.ndarray, G: np.ndarray = G) -> float:
            R, R_gt = T[None, :3, :3], G[None, :3, :3]
            return float(rotation_error_deg(R, R_gt, symmetries=predictor.symmetry)[0])

        t0 = time.perf_counter()
        old = refine_pose_icp(scan.xyz[scan.valid], pose.T_network, model)
        t1 = time.perf_counter()
        sel = refine_and_select(
            scan.xyz, scan.valid, pose.T_network, model, predictor.refine_config
        )
        conf = predictor.calibration.confidence(sel.verification)
        t2 = time.perf_counter()
        rows.append(
            {
                "old": err(old.T_cam_bin),
                "new": err(sel.T_cam_bin),
                "net": err(pose.T_network),
                "old_ms": (t1 - t0) * 1e3,
                "new_ms": (t2 - t1) * 1e3,
                "verified": predictor.calibration.verified(conf),
                "confidence": conf,
                "chosen": sel.chosen.source,
            }
        )
        print(f"\r{root.name}: {i + 1}/{len(entries)}", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    return {"root": str(root), "shape": scan.xyz.shape[:2], "rows": rows}


def _pct_or_dash(x: float) -> str:
    """A table cell: ``x`` as a percentage, or a dash when there is nothing to measure."""
    return "– |" if x != x else f"{100 * x:.1f} % |"


def summary(res: dict) -> dict:
    rows = res["rows"]

    def col(k: str) -> np.ndarray:
        return np.array([r[k] for r in rows], dtype=np.float64)

    ver = np.array([r["verified"] for r in rows], dtype=bool)
    new = col("new")
    return {
        "n": len(rows),
        "old_lt2": float((col("old") < 2).mean()),
        "new_lt2": float((new < 2).mean()),
        "old_lt5": float((col("old") < 5).mean()),
        "new_lt5": float((new < 5).mean()),
        "old_median": float(np.median(col("old"))),
        "new_median": float(np.median(new)),
        "old_ms": float(col("old_ms").mean()),
        "new_ms": float(col("new_ms").mean()),
        "new_ms_max": float(col("new_ms").max()),
        "verified": float(ver.mean()),
        "n_verified": int(ver.sum()),
        "verified_lt5": float((new[ver] < 5).mean()) if ver.any() else float("nan"),
        "verified_wrong": int((new[ver] >= 5).sum()),
        "unverified_lt5": float((new[~ver] < 5).mean()) if (~ver).any() else float("nan"),
        "turned_chosen": int(sum("yaw" in r["chosen"] for r in rows)),
        "network_chosen": int(sum(r["chosen"] == "network" for r in rows)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="held-out root (accuracy)")
    ap.add_argument("--timing-data", type=Path, default=None, help="516x386 root (time)")
    ap.add_argument("--scans", type=int, default=None, help="at most this many per root")
    ap.add_argument("--out", type=Path, default=Path("docs/bench/verify.md"))
    args = ap.parse_args()
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    import torch

    from binpose.predictor import Predictor

    torch.set_num_threads(2)
    predictor = Predictor.from_checkpoint("pretrained")
    results = [run_root(predictor, args.data, args.scans)]
    if args.timing_data is not None:
        results.append(run_root(predictor, args.timing_data, args.scans))
    cmd = "    .venv/bin/python bench/bench_verify.py " + " ".join(sys.argv[1:])
    lines = [
        "# Refinement with hypotheses and verification (`bench/bench_verify.py`)",
        "",
        cmd,
        "",
        "Both sides start from the shipped model's network pose of the same scans, with the "
        "same points and bin model, one after the other per scan, on the 2-core machine while "
        "nothing else heavy ran. Baseline: today's ICP (`refine_pose_icp`: the network's "
        "pose and its symmetric twin, kept by ICP's fit cost). New: `refine_and_select` (also "
        "the 90° turns, the best-verified candidate kept) plus the calibrated confidence: "
        "what `--refine icp` now does. Errors symmetry-aware, degrees.",
        "",
        "| root | scans | size | < 2° ICP | < 2° new | < 5° ICP | < 5° new | median ICP "
        "| median new | ms ICP | ms new | ratio | verified | verified < 5° | unverified < 5° |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for res in results:
        s = summary(res)
        h, w = res["shape"]
        lines.append(
            f"| `{res['root']}` | {s['n']} | {w}×{h} | {100 * s['old_lt2']:.1f} % | "
            f"{100 * s['new_lt2']:.1f} % | {100 * s['old_lt5']:.1f} % | "
            f"{100 * s['new_lt5']:.1f} % | {s['old_median']:.2f} | {s['new_median']:.2f} | "
            f"{s['old_ms']:.0f} | {s['new_ms']:.0f} | {s['new_ms'] / s['old_ms']:.2f} | "
            f"{100 * s['verified']:.1f} % ({s['n_verified']}) | "
            f"{100 * s['verified_lt5']:.2f} % ({s['verified_wrong']} wrong) | "
            + _pct_or_dash(s["unverified_lt5"])
        )
        print(s)
    lines.append("")
    for res in results:
        s = summary(res)
        lines.append(
            f"- `{res['root']}`: the network's own pose kept on {s['network_chosen']} scans, a "
            f"90°-turn hypothesis on {s['turned_chosen']}; slowest scan {s['new_ms_max']:.0f} ms."
        )
    s0 = summary(results[0])

    def met(ok: bool) -> str:
        return "met" if ok else "**missed**"

    lines += [
        "",
        f"Targets of the verification issue, on `{results[0]['root']}`: after refinement "
        f">= 97 % < 2°: **{100 * s0['new_lt2']:.1f} %** ({met(s0['new_lt2'] >= 0.97)}); "
        "of the verified >= 99.5 % < 5° with >= 90 % verified: "
        f"**{100 * s0['verified_lt5']:.2f} %** of **{100 * s0['verified']:.1f} %** "
        f"({met(s0['verified_lt5'] >= 0.995 and s0['verified'] >= 0.90)}).",
    ]
    if len(results) > 1:
        s1 = summary(results[1])
        h, w = results[1]["shape"]
        lines.append(
            f"Refinement + verification <= 1.5 s per scan at 516×386: **{s1['new_ms']:.0f} ms** "
            f"mean at {w}×{h} ({met(w == 516 and s1['new_ms'] <= 1500)}), slowest scan "
            f"{s1['new_ms_max']:.0f} ms, {s1['new_ms'] / s1['old_ms']:.2f}× today's ICP."
        )
    plot = args.out.with_name(args.out.stem + "_risk_coverage.png")
    from binpose.evaluation.plots import RiskCurve, plot_risk_coverage

    curves = [
        RiskCurve(
            f"{Path(res['root']).name} ({len(res['rows'])} scans)",
            np.array([r["confidence"] for r in res["rows"]]),
            np.array([r["new"] for r in res["rows"]]),
            threshold=predictor.calibration.threshold,
        )
        for res in results
    ]
    plot_risk_coverage(curves, plot, title="shipped model: refined poses by confidence")
    lines += ["", f"![risk-coverage]({plot.name})", ""]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(args.out)


if __name__ == "__main__":
    main()
