"""``binpose demo``: the README's first command, end to end on freshly simulated scans.

simulate (a held-out root with settings the pretrained model was not trained on, a small
training root) -> fine-tune the shipped pretrained model briefly -> evaluate both on the held-out
root (network alone and with ICP) -> print the table -> write a rerun review recording.
Every step runs the same code as the corresponding ``binpose`` subcommand (it calls them
in-process), so the demo is also a smoke test of the whole tool.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from binpose._deps import require

DEFAULTS: dict[str, Any] = {
    "out": "demo_out",
    "scenes": 6,
    "test_scenes": 20,
    "scans_per_scene": 8,
    "epochs": 2,
    "seed": 0,
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="evaluate the pretrained model on fresh held-out scans, fine-tune it briefly, review",
        description=(
            "End-to-end demo on a built-in default: simulates a held-out root in the bin "
            "dataset's format with generator settings the pretrained model was not trained on "
            "(the first model's held-out root: the golden_bin class, a scanner 1.5x noisier, "
            "another seed) and a small training root; evaluates the pretrained model shipped "
            "with binpose on the held-out scans "
            "(network alone and with ICP refinement); fine-tunes it briefly on the training "
            "root (binpose train --init pretrained) and evaluates that too; writes a rerun "
            "review recording. About 5 minutes on 2 cores."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path(DEFAULTS["out"]), help="output folder")
    p.add_argument("--scenes", type=int, default=DEFAULTS["scenes"], help="training scenes")
    p.add_argument("--test-scenes", type=int, default=DEFAULTS["test_scenes"])
    p.add_argument("--scans-per-scene", type=int, default=DEFAULTS["scans_per_scene"])
    p.add_argument("--epochs", type=int, default=DEFAULTS["epochs"], help="fine-tuning epochs")
    p.add_argument("--seed", type=int, default=DEFAULTS["seed"])
    p.add_argument(
        "--no-refine", action="store_true", help="skip refinement (evaluation and review)"
    )
    p.set_defaults(func=run)


def _step(title: str) -> float:
    print(f"\n== {title}", flush=True)
    return time.perf_counter()


def _simulate(cli: Any, root: Path, preset: str, scenes: int, scans: int, seed: int) -> int:
    return int(
        cli(
            [
                "data",
                "simulate",
                "--out",
                str(root),
                "--preset",
                preset,
                "--overwrite",
                "--scenes",
                str(scenes),
                "--scans-per-scene",
                str(scans),
                "--seed",
                str(seed),
                "--width",
                "258",
                "--height",
                "193",
            ]
        )
    )


def run(args: argparse.Namespace) -> int:
    from binpose.cli import main as cli
    from binpose.pretrained import PRETRAINED

    require("rerun", "binpose demo")  # its last step records a review: fail now, not then

    out: Path = args.out
    data_train, data_test, runs = out / "data" / "train", out / "data" / "test", out / "runs"
    t_all = time.perf_counter()

    t0 = _step("1/4 simulating scans (binpose data simulate --preset held-out / recipe-train)")
    # seeds apart from those of the recipe's training (1) and held-out (9001) roots
    if _simulate(
        cli, data_test, "held-out", args.test_scenes, args.scans_per_scene, args.seed + 5000
    ):
        return 1
    if _simulate(
        cli, data_train, "recipe-train", args.scenes, args.scans_per_scene, args.seed + 6000
    ):
        return 1
    print(f"   done in {time.perf_counter() - t0:.0f} s")

    t0 = _step("2/4 fine-tuning the pretrained model briefly (binpose train --init pretrained)")
    rc = cli(
        [
            "train",
            str(data_train),
            "--out",
            str(runs),
            "--init",
            PRETRAINED,
            "--epochs",
            str(args.epochs),
            "--lr",
            "1e-4",
            "--seed",
            str(args.seed),
            "--overwrite",
        ]
    )
    if rc != 0:
        return rc
    tuned = sorted(str(p) for p in runs.glob("*/best.pt"))
    print(f"   done in {time.perf_counter() - t0:.0f} s")

    t0 = _step("3/4 evaluating on the held-out root: pretrained and fine-tuned (binpose evaluate)")
    # one evaluation per model: both are head 24, so one table would show two identical ids
    for label, ckpt, refine in (
        ("pretrained", PRETRAINED, not args.no_refine),
        ("fine-tuned", tuned[0], False),
    ):
        print(f"\n-- {label}: {ckpt}" + (" (network alone and with ICP)" if refine else ""))
        eval_args = ["evaluate", ckpt, "--data", str(data_test), "--split", "test"]
        eval_args += ["--out", str(out / "evaluation" / label)] + (["--refine", "icp"] * refine)
        rc = cli(eval_args)
        if rc != 0:
            return rc
    print(f"   done in {time.perf_counter() - t0:.0f} s")

    t0 = _step("4/4 writing a rerun review recording (binpose view)")
    rrd = out / "review.rrd"
    view_args = ["view", str(data_test), "--checkpoint", PRETRAINED, "--out", str(rrd)]
    rc = cli(view_args + ([] if args.no_refine else ["--refine", "icp"]))
    if rc != 0:
        return rc

    print(f"\nDemo finished in {time.perf_counter() - t_all:.0f} s.")
    print(f"  datasets:     {data_test} (held-out)  {data_train} (fine-tuning)")
    print(f"  checkpoints:  pretrained (binpose/models/pretrained.pt), fine-tuned {runs}/")
    print(
        f"  evaluation:   {out / 'evaluation'}/pretrained, /fine-tuned (table with the "
        "share of poses verified, accuracy curves, risk-coverage plot, per-scan CSV)"
    )
    print(f"  recording:    {rrd}  (open with: rerun {rrd})")
    return 0
