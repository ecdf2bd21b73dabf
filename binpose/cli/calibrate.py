"""``binpose calibrate``: fit the confidence of verified poses on annotated scans."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from binpose._deps import require
from binpose.cli import _outputs as shared
from binpose.errors import BinposeError
from binpose.evaluation.evaluate import select_entries

DESCRIPTION = """\
Fit the calibrated confidence and the verified threshold of a checkpoint on annotated
scans it was not trained on (and that you do not report figures on).

Every scan is predicted and refined as `binpose predict --refine icp` does; every pose the
refinement considered (the network's, each ICP result from the network's pose, its
symmetric twin and the 90-degree turns) is verified against the scan and labelled correct
(rotation < 5 deg and translation < 10 mm against the annotation). A logistic regression
on the verification features gives the confidence; the verified threshold is the lowest at
which the poses kept are correct at --precision (default 0.995).

The result is a JSON file beside the checkpoint, <stem>.calibration.json, which binpose
predict / evaluate / view / serve then use for that checkpoint (without one they use the
calibration shipped with binpose).
"""

EPILOG = """\
examples:
  binpose data simulate --preset held-out --out data/calib --scenes 60 --scans-per-scene 10 \\
      --width 258 --height 193 --seed 9100
  binpose calibrate runs/exp1/binsym9d-l2/best.pt --data data/calib
"""


HELP = "fit a checkpoint's confidence and verified threshold on annotated scans"
"""The one-line help of the command in ``binpose --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = shared.add_command(sub, "calibrate", help=HELP, description=DESCRIPTION, epilog=EPILOG)
    shared.add_checkpoint_arg(p)
    p.add_argument("--data", type=Path, required=True, metavar="ROOT", help="annotated scans")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="calibration JSON to write (default: <checkpoint stem>.calibration.json beside it)",
    )
    p.add_argument(
        "--precision",
        type=float,
        default=0.995,
        help="share of verified poses that must be correct on these scans (default: 0.995)",
    )
    shared.add_z_range_arg(p)
    shared.add_bin_args(p, roi=False, fill=False)
    shared.add_device_arg(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from binpose.bins.catalogue import AUTO
    from binpose.evaluation.calibrate import collect_calibration_samples
    from binpose.predictor import Predictor
    from binpose.pretrained import is_shipped_model, resolve_checkpoint
    from binpose.refine.confidence import calibration_path_for, fit_calibration

    if not 0.5 <= args.precision <= 1.0:
        raise BinposeError(f"--precision must be in [0.5, 1], got {args.precision}")
    if args.bin is not None and args.bin.strip().lower() == AUTO:
        raise BinposeError("--bin auto: calibrate against one bin; name it (or leave --bin out)")
    require("sklearn", "binpose calibrate")  # before the predictions over --data
    chosen_bin = shared.bin_choice(args.bin)
    checkpoint = resolve_checkpoint(args.checkpoint)
    out = args.out or calibration_path_for(checkpoint)
    if args.out is None and is_shipped_model(checkpoint):
        raise BinposeError(
            "calibrating the shipped model: give --out (its default calibration lives inside "
            f"the installed package, {out})"
        )
    entries = select_entries(args.data)
    predictor = Predictor.from_checkpoint(
        checkpoint, device=args.device, calibration=False, companion=False
    ).set_defaults(bin_model=chosen_bin)
    samples = collect_calibration_samples(
        predictor, entries, progress=not args.no_progress, z_range_mm=shared.z_range_from_args(args)
    )
    for path, reason in samples.skipped:
        print(f"warning: skipped {path}: {reason}", file=sys.stderr)
    command = "binpose calibrate " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    cal = fit_calibration(
        samples.features,
        samples.correct,
        target_precision=args.precision,
        eligible=~samples.ambiguous,
        info={
            "data": str(args.data),
            "scans": samples.scans,
            "checkpoint_fingerprint": predictor.checkpoint.fingerprint,
            "command": command,
        },
    )
    cal.save(out)
    info = cal.info
    conf = cal.confidence_from_features(samples.features[samples.final])
    ok_final = samples.correct[samples.final]
    kept = (conf >= cal.threshold) & ~samples.ambiguous[samples.final]
    precision = float(ok_final[kept].mean()) if kept.any() else float("nan")
    print(
        f"calibrated on {samples.scans} scans, {info['poses']} candidate poses "
        f"({info['correct']} correct): threshold {cal.threshold:.3f} keeps "
        f"{info['coverage_at_threshold']:.1%} of the candidates at precision "
        f"{info['precision_at_threshold']:.2%} ({info['ambiguous']} ambiguous, never verified)"
    )
    print(
        f"final poses on these scans: {kept.mean():.1%} verified, {precision:.2%} of them correct"
    )
    print(f"wrote {out}")
    return 0
