"""``binpose demo``: the README's first command, end to end on a small simulated dataset.

simulate (train + test roots) -> train the five best heads -> evaluate on the test root
-> print the paper's table -> write a rerun review recording. Every step runs the same
code as the corresponding ``binpose`` subcommand (it calls them in-process), so the demo
is also a smoke test of the whole tool.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

DEFAULTS: dict[str, Any] = {
    "out": "demo_out",
    "scenes": 6,
    "test_scenes": 2,
    "scans_per_scene": 10,
    "width": 96,
    "height": 72,
    "epochs": 8,
    "seed": 0,
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="simulate a small dataset, train the five best heads, evaluate, print the table",
        description=(
            "End-to-end demo on a built-in default: simulates a training root and a test "
            "root in the bin dataset's format, trains the paper's five best heads (ids 11, "
            "15, 18, 19, 20) briefly on the CPU, evaluates them on the test root (with and "
            "without ICP refinement) and prints the paper's table. A few minutes on 2 cores."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path(DEFAULTS["out"]), help="output folder")
    p.add_argument("--scenes", type=int, default=DEFAULTS["scenes"], help="training scenes")
    p.add_argument("--test-scenes", type=int, default=DEFAULTS["test_scenes"])
    p.add_argument("--scans-per-scene", type=int, default=DEFAULTS["scans_per_scene"])
    p.add_argument("--width", type=int, default=DEFAULTS["width"], help="network input width")
    p.add_argument("--height", type=int, default=DEFAULTS["height"])
    p.add_argument("--epochs", type=int, default=DEFAULTS["epochs"])
    p.add_argument("--seed", type=int, default=DEFAULTS["seed"])
    p.add_argument("--no-refine", action="store_true", help="skip the ICP evaluation")
    p.set_defaults(func=run)


def _step(title: str) -> float:
    print(f"\n== {title}", flush=True)
    return time.perf_counter()


def run(args: argparse.Namespace) -> int:
    from binpose.cli import main as cli

    out: Path = args.out
    data_train, data_test, runs = out / "data" / "train", out / "data" / "test", out / "runs"
    t_all = time.perf_counter()

    t0 = _step("1/4 simulating scans (binpose data simulate)")
    sim = ["--scans-per-scene", str(args.scans_per_scene), "--width", "258", "--height", "193"]
    sim += ["--overwrite"]
    if (
        cli(
            [
                "data",
                "simulate",
                "--out",
                str(data_train),
                "--scenes",
                str(args.scenes),
                "--seed",
                str(args.seed),
                *sim,
            ]
        )
        != 0
    ):
        return 1
    if (
        cli(
            [
                "data",
                "simulate",
                "--out",
                str(data_test),
                "--scenes",
                str(args.test_scenes),
                "--seed",
                str(args.seed + 1000),
                *sim,
            ]
        )
        != 0
    ):
        return 1
    print(f"   done in {time.perf_counter() - t0:.0f} s")

    t0 = _step("2/4 training the five best heads (binpose train)")
    rc = cli(
        [
            "train",
            str(data_train),
            "--out",
            str(runs),
            "--epochs",
            str(args.epochs),
            "--width",
            str(args.width),
            "--height",
            str(args.height),
            "--seed",
            str(args.seed),
            "--overwrite",
        ]
    )
    if rc != 0:
        return rc
    print(f"   done in {time.perf_counter() - t0:.0f} s")

    t0 = _step("3/4 evaluating on the held-out test root (binpose evaluate)")
    ckpts = sorted(str(p) for p in runs.glob("*/best.pt"))
    eval_args = [
        "evaluate",
        *ckpts,
        "--data",
        str(data_test),
        "--split",
        "test",
        "--out",
        str(out / "evaluation"),
    ]
    if not args.no_refine:
        eval_args += ["--refine", "icp"]
    rc = cli(eval_args)
    if rc != 0:
        return rc
    print(f"   done in {time.perf_counter() - t0:.0f} s")

    t0 = _step("4/4 writing a rerun review recording (binpose view)")
    rrd = out / "review.rrd"
    rc = cli(["view", str(data_test), "--checkpoint", ckpts[0], "--out", str(rrd)])
    if rc != 0:
        return rc

    print(f"\nDemo finished in {time.perf_counter() - t_all:.0f} s.")
    print(f"  datasets:     {data_train}  {data_test}")
    print(f"  checkpoints:  {runs}/<config>/best.pt (and last.pt, metrics.csv, curves.png)")
    print(f"  evaluation:   {out / 'evaluation'} (table, accuracy curves, per-scan CSV)")
    print(f"  recording:    {rrd}  (open with: rerun {rrd})")
    return 0
