"""Accuracy benchmark: the paper's bin table on a fixed simulated benchmark, before/after ICP.

Stages (each skipped when its output exists, so an interrupted run continues):

1. simulate a training root and a test root (seeded; the test root has >= 20 scenes, its
   seed disjoint from every seed the tests use) with ``binpose data simulate``;
2. train the five heads of the paper's bin experiment (11, 15, 18, 19, 20) and two beyond
   configs (21 svd9d e_RE, 23 sym10d e_RE) with ``binpose train`` on a configurable budget;
3. evaluate every best.pt on the test root through the Predictor, before and after ICP
   (``binpose.evaluation``), and print the paper's table next to the paper's numbers;
4. an ICP basin sweep: ICP started from the ground truth rotated by 5..45 degrees (and
   shifted by 30 mm) on the test scans, the share that comes back under 1 degree / 2 and
   5 degrees: what ICP adds to a network of the paper's accuracy (23 deg mean).

Usage (the budget of docs/bench/accuracy.md)::

    .venv/bin/python bench/bench_accuracy.py --out bench_out/accuracy \\
        --train-scenes 20 --train-scans 8 --test-scenes 20 --test-scans 2 \\
        --width 128 --height 96 --epochs 8

Writes OUT/accuracy.md (the tables) and OUT/accuracy.json, plus OUT/eval/ (table.md,
per_scan.csv, curves.png, ...). A short CPU budget is far from the paper's 200 epochs on a
GPU: read the network numbers as a smoke test of the pipeline, the ICP numbers as what the
refinement does with the network's poses.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

# the paper's Tables (rotation-representations-paper.tex, "Real Data Results")
PAPER = {
    "real only": {
        11: (57.94, 42.68, 0.01, 0.02, 0.08),
        15: (23.35, 15.22, 0.08, 0.16, 0.34),
        18: (23.16, 13.93, 0.05, 0.17, 0.38),
        19: (27.97, 23.38, 0.02, 0.07, 0.17),
        20: (25.26, 15.32, 0.03, 0.14, 0.31),
    },
    "all data": {
        11: (41.99, 27.46, 0.02, 0.07, 0.18),
        15: (18.64, 9.54, 0.11, 0.27, 0.45),
        18: (18.41, 8.32, 0.07, 0.26, 0.48),
        19: (21.65, 16.32, 0.09, 0.19, 0.35),
        20: (19.51, 10.44, 0.10, 0.26, 0.45),
    },
}
HEADS = (11, 15, 18, 19, 20, 21, 23)
SWEEP_DEG = (5.0, 10.0, 15.0, 23.0, 30.0, 45.0)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("bench_out/accuracy"))
    p.add_argument("--seed", type=int, default=7000, help="train root seed (test: seed+1)")
    p.add_argument("--train-scenes", type=int, default=20)
    p.add_argument("--train-scans", type=int, default=8, help="scans per training scene")
    p.add_argument("--test-scenes", type=int, default=20)
    p.add_argument("--test-scans", type=int, default=2, help="scans per test scene")
    p.add_argument("--sim-width", type=int, default=258, help="simulated scan width px")
    p.add_argument("--sim-height", type=int, default=193)
    p.add_argument("--width", type=int, default=128, help="network input width px")
    p.add_argument("--height", type=int, default=96)
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--heads", type=int, nargs="+", default=list(HEADS))
    p.add_argument("--sweep-scans", type=int, default=20, help="test scans in the ICP sweep")
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    return p.parse_args(argv)


def _cli(argv: list[str]) -> None:
    from binpose.cli import main

    print("$ binpose " + " ".join(argv), flush=True)
    rc = main(argv)
    if rc != 0:
        raise SystemExit(f"binpose {argv[0]} failed with exit code {rc}")


def simulate(root: Path, scenes: int, scans: int, seed: int, args) -> float:
    if any(root.glob("*/scan_*.txt")):
        print(f"{root}: exists, reused", flush=True)
        return 0.0
    t0 = time.perf_counter()
    _cli(
        [
            "data",
            "simulate",
            "--out",
            str(root),
            "--scenes",
            str(scenes),
            "--scans-per-scene",
            str(scans),
            "--width",
            str(args.sim_width),
            "--height",
            str(args.sim_height),
            "--seed",
            str(seed),
            "--quiet",
        ]
    )
    return time.perf_counter() - t0


def train(train_root: Path, runs: Path, args) -> dict[int, float]:
    from binpose.rotations import get_config

    times: dict[int, float] = {}
    for head in args.heads:
        done = runs / get_config(head).name / "last.pt"
        t0 = time.perf_counter()
        argv = [
            "train",
            str(train_root),
            "--head",
            str(head),
            "--epochs",
            str(args.epochs),
            "--width",
            str(args.width),
            "--height",
            str(args.height),
            "--batch-size",
            str(args.batch_size),
            "--out",
            str(runs),
            "--seed",
            "0",
            "--no-progress",
        ]
        if done.is_file():
            argv.append("--resume")
        _cli(argv)
        times[head] = time.perf_counter() - t0
    return times


def icp_sweep(entries, n_scans: int, seed: int = 0) -> dict[str, object]:
    """ICP from the ground truth rotated by each angle about a random axis, + 30 mm."""
    from scipy.spatial.transform import Rotation

    from binpose.refine import load_bin_model_cached, refine_pose_icp
    from binpose.scans import read_scan

    rng = np.random.default_rng(seed)
    rows = []
    t_icp = []
    for e in entries[:n_scans]:
        scan = read_scan(e.txt_path)
        model = load_bin_model_cached(Path(e.txt_path).parent / "bin.stl")
        T = scan.T_cam_bin
        for deg in SWEEP_DEG:
            axis = rng.normal(size=3)
            dt = rng.normal(size=3)
            T0 = T.copy()
            T0[:3, :3] = (
                Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(deg)).as_matrix()
                @ T[:3, :3]
            )
            T0[:3, 3] += dt / np.linalg.norm(dt) * 30.0
            t0 = time.perf_counter()
            res = refine_pose_icp(scan.xyz[scan.valid], T0, model)
            t_icp.append(time.perf_counter() - t0)
            err = res.pose.errors_to(T)  # under the bin's symmetry, as the ICP's starts
            rows.append((deg, err.rotation_deg, err.translation_mm, bool(res.accepted)))
    table = {}
    for deg in SWEEP_DEG:
        r = [x for x in rows if x[0] == deg]
        errs = np.array([x[1] for x in r])
        terr = np.array([x[2] for x in r])
        table[deg] = {
            "n": len(r),
            "under_1deg": float(np.mean(errs < 1.0)),
            "under_2deg": float(np.mean(errs < 2.0)),
            "under_5deg": float(np.mean(errs < 5.0)),
            "median_deg": float(np.median(errs)),
            "median_t_mm": float(np.median(terr)),
            "accepted": float(np.mean([x[3] for x in r])),
        }
    return {"by_angle": table, "icp_ms_mean": 1e3 * float(np.mean(t_icp)), "runs": len(rows)}


def report(evals, sweep, meta) -> str:
    from binpose.evaluation.tables import PAPER_COLUMNS, Column, format_markdown_table
    from binpose.rotations import get_config

    lines = [
        "# Accuracy benchmark (simulated bins)",
        "",
        f"Test root: {meta['test_scans']} scans in {meta['test_scenes']} simulated scenes "
        f"(seed {meta['seed'] + 1}); training root: {meta['train_scans']} scans "
        f"in {meta['train_scenes']} scenes (seed {meta['seed']}; split i % 5 == 0 -> val; "
        "a third of the scenes synthetic-like, as the dataset's 'all data'). "
        f"Budget: {meta['epochs']} epochs at {meta['width']}x{meta['height']} px, batch "
        f"{meta['batch_size']}, on {meta['device']} "
        f"(training {meta['train_s'] / 60:.1f} min, evaluation {meta['eval_s'] / 60:.1f} min). "
        "The paper trained 200 epochs on a GPU on real scans: this is a short CPU budget.",
        "",
        "Rotation errors in degrees (symmetry-aware), mAA as fractions, translation in mm; "
        "best values bold.",
        "",
        "## binpose, network only",
        "",
        format_markdown_table([e.table_row() for e in evals]),
        "## binpose, after ICP (point-to-plane against the scene's bin.stl)",
        "",
        format_markdown_table([e.table_row(icp=True) for e in evals]),
        "ICP accepted: "
        + ", ".join(f"{e.config_id}: {e.to_dict()['icp']['accepted_rate']:.0%}" for e in evals),
        "",
    ]
    cols = [c for c in PAPER_COLUMNS if not c.key.startswith("t_")]
    for exp, table in PAPER.items():
        rows = []
        for cid, (mean, med, a5, a10, a20) in table.items():
            cfg = get_config(cid)
            rows.append(
                {
                    "id": cid,
                    "representation": cfg.representation.label,
                    "loss": cfg.loss_label,
                    "mean": mean,
                    "median": med,
                    "maa5": a5,
                    "maa10": a10,
                    "maa20": a20,
                }
            )
        title = f"## The paper, real bins ({exp}; 200 epochs)"
        lines += [title, "", format_markdown_table(rows, cols)]
    # what ICP does with the network's poses, by how far off the network was (all heads)
    net = np.concatenate([e.rot_errors() for e in evals])
    after = np.concatenate([e.rot_errors(icp=True) for e in evals])
    bins = [(0, 15), (15, 30), (30, 45), (45, 90), (90, 180.01)]
    cond_rows = []
    for lo, hi in bins:
        m = (net >= lo) & (net < hi)
        if m.any():
            cond_rows.append(
                {
                    "bin": f"{lo:g}-{min(hi, 180):g}",
                    "n": int(m.sum()),
                    "under_1deg": float(np.mean(after[m] < 1.0)),
                    "under_5deg": float(np.mean(after[m] < 5.0)),
                    "median_after": float(np.median(after[m])),
                }
            )
    cond_cols = (
        Column("bin", "network error (°)"),
        Column("n", "scans x heads"),
        Column("under_1deg", "< 1° after ICP", ".2f"),
        Column("under_5deg", "< 5° after ICP", ".2f"),
        Column("median_after", "median after ICP (°)", ".2f"),
    )
    lines += [
        "## ICP on the network's poses, by the network's error (all heads pooled)",
        "",
        format_markdown_table(cond_rows, cond_cols, mark_best=False),
    ]
    sweep_cols = (
        Column("deg", "start error (°)", ".0f"),
        Column("n", "runs"),
        Column("under_1deg", "< 1°", ".2f"),
        Column("under_2deg", "< 2°", ".2f"),
        Column("under_5deg", "< 5°", ".2f"),
        Column("median_deg", "median after (°)", ".2f"),
        Column("median_t_mm", "median t after (mm)", ".1f"),
        Column("accepted", "accepted", ".2f"),
    )
    sweep_rows = [{"deg": d, **v} for d, v in sweep["by_angle"].items()]
    lines += [
        "## ICP basin: started from the ground truth rotated by a given angle (+ 30 mm)",
        "",
        format_markdown_table(sweep_rows, sweep_cols, mark_best=False),
        f"{sweep['runs']} ICP runs, {sweep['icp_ms_mean']:.0f} ms each on average.",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    args = parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    from binpose.evaluation import evaluate_checkpoints, select_entries, write_reports
    from binpose.rotations import get_config
    from binpose.scans.discovery import discover

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    train_root, test_root, runs = out / "data" / "train", out / "data" / "test", out / "runs"
    t_all = time.perf_counter()
    sim_s = simulate(train_root, args.train_scenes, args.train_scans, args.seed, args)
    sim_s += simulate(test_root, args.test_scenes, args.test_scans, args.seed + 1, args)
    t0 = time.perf_counter()
    train_times = train(train_root, runs, args)
    train_s = time.perf_counter() - t0

    ckpts = [runs / get_config(h).name / "best.pt" for h in args.heads]
    entries = select_entries(test_root, "test")
    t0 = time.perf_counter()
    evals = evaluate_checkpoints(ckpts, entries, refine="icp", progress=sys.stderr.isatty())
    eval_s = time.perf_counter() - t0
    write_reports(evals, out / "eval", title="accuracy benchmark (test root)")
    t0 = time.perf_counter()
    sweep = icp_sweep(entries, args.sweep_scans)
    sweep_s = time.perf_counter() - t0
    meta = {
        "seed": args.seed,
        "train_scenes": args.train_scenes,
        "train_scans": len(discover(train_root).entries),
        "test_scenes": args.test_scenes,
        "test_scans": len(entries),
        "epochs": args.epochs,
        "width": args.width,
        "height": args.height,
        "batch_size": args.batch_size,
        "device": f"CPU ({os.cpu_count()} cores, {args.threads} torch threads)",
        "train_s": train_s,
        "eval_s": eval_s,
        "sim_s": sim_s,
        "sweep_s": sweep_s,
        "train_s_per_head": {str(k): v for k, v in train_times.items()},
        "total_s": time.perf_counter() - t_all,
        "command": "python bench/bench_accuracy.py " + " ".join(argv or sys.argv[1:]),
    }
    md = report(evals, sweep, meta)
    (out / "accuracy.md").write_text(md, encoding="utf-8")
    (out / "accuracy.json").write_text(
        json.dumps(
            {"meta": meta, "results": [e.to_dict() for e in evals], "icp_sweep": sweep},
            indent=2,
            default=float,
        ),
        encoding="utf-8",
    )
    print(md)
    print(f"total {meta['total_s'] / 60:.1f} min -> {out / 'accuracy.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
