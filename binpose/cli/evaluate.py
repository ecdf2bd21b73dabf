"""``binpose evaluate``: the paper's results table for one or more checkpoints."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from binpose.cli import _outputs as shared
from binpose.errors import BinposeError
from binpose.evaluation.evaluate import SPLIT_CHOICES, evaluate_checkpoints, select_entries
from binpose.evaluation.report import markdown_report, results_json, write_reports

if TYPE_CHECKING:
    from binpose.pose import Pose
    from binpose.predictor import Predictor
    from binpose.scans.types import Scan

DESCRIPTION = """\
Evaluate checkpoints on a dataset root and print the paper's table: Id, Representation,
Loss, Mean, Median, mAA(5°), mAA(10°), mAA(20°) (symmetry-aware rotation error, degrees;
mAA as fractions), plus the translation error (mean and median, mm). The best value of
each column is bold. Writes to --out: table.md, table.csv, results.json, per_scan.csv
(every scan's errors, with the final pose's confidence and verified flag), curves.png
(accuracy curves, log x-axis) and risk_coverage.png (the share of kept poses off by >= 5
deg against the share kept, most confident first). table.md ends with the share of final
poses verified and the accuracy of the verified and the unverified ones.

Splits: test = the root used whole (the papers' test folder); val = the entries with
i % 5 == 0 of the root's sorted order (the papers' validation split of a training
folder); all = every entry. --real-only drops synthetic scenes.

With --refine icp each pose is also refined by ICP against the bin model (the scene's
bin.stl, else the checkpoint's box, else the grey-box dimensions) and both the network's
and the refined numbers are reported (JSON: under "icp").

A scan that cannot be used (unreadable or corrupt files, a malformed annotation, too few
valid points) is skipped with a warning and listed at the end of table.md and under
"skipped" in results.json; --strict stops at the first one instead.

Beside the paper's metrics, BOP's pose errors (ADD-S, MSSD, AR_MSSD) are reported.
--bop-csv FILE writes the final poses in the BOP toolkit's results format; --extrinsic FILE
(camera -> robot base) and --units m add each final pose in that frame and unit to
per_scan.csv (column pose_out: frame, unit, 16 numbers).
"""

EPILOG = """\
examples:
  binpose evaluate runs/exp1/*/best.pt --data data/sim_test
  binpose evaluate runs/exp1/gs6d-ere/best.pt --data data/sim --split val --refine icp
  binpose evaluate runs/exp1/*/best.pt --data VISIGRAPP_TEST --real-only --json
"""


HELP = "the paper's table (mean/median/mAA, translation) for checkpoints on a root"
"""The one-line help of the command in ``binpose --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = shared.add_command(sub, "evaluate", help=HELP, description=DESCRIPTION, epilog=EPILOG)
    p.add_argument(
        "checkpoints",
        nargs="+",
        type=Path,
        metavar="CHECKPOINT",
        help=".pt files, .onnx files from binpose export, or 'pretrained' (the shipped model)",
    )
    p.add_argument("--data", type=Path, required=True, metavar="ROOT", help="dataset root")
    p.add_argument(
        "--split", choices=SPLIT_CHOICES, default="test", help="which entries (default: test)"
    )
    p.add_argument("--real-only", action="store_true", help="only real (non-synthetic) scenes")
    shared.add_refine_arg(
        p, default="none", help="also refine with ICP and report before/after (default: none)"
    )
    p.add_argument("--json", action="store_true", help="print a JSON list instead of the table")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="report folder (default: <first checkpoint's folder>/eval_<split>)",
    )
    shared.add_device_arg(p)
    p.add_argument("--batch-size", type=int, default=8, help="scans per forward (default: 8)")
    p.add_argument(
        "--strict",
        action="store_true",
        help="stop at the first bad scan instead of skipping and listing it",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    shared.add_bin_args(p)
    shared.add_frame_args(p)
    shared.add_bop_arg(p)
    shared.add_z_range_arg(p)
    shared.add_bin_decode_arg(p, training=False)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from binpose.bop import BinBopWriter

    if args.batch_size < 1:
        raise BinposeError(f"--batch-size must be >= 1, got {args.batch_size}")
    frame = shared.frame_from_args(args)
    entries = select_entries(args.data, args.split, args.real_only)
    shared.bin_choice(args.bin)  # an unknown --bin is refused before any model loads
    writers: dict[int, BinBopWriter] = {}

    def collect(predictor: Predictor, scan: Scan, pose: Pose) -> None:
        if args.bop_csv is None:
            return
        if id(predictor) not in writers:
            path = args.bop_csv
            if len(args.checkpoints) > 1:  # one file per checkpoint, in the given order
                tag = f"{len(writers)}_{predictor.config.name}"
                path = path.with_name(f"{path.stem}_{tag}{path.suffix}")
            writers[id(predictor)] = BinBopWriter(path)
        # the scene's own mesh (the ground truth's object), also with --bin: a BOP
        # evaluation scores each estimate against the ground truth of its obj_id
        writers[id(predictor)].add(
            scan.path, pose, predictor.bin_model_for(scan), predictor.symmetry
        )

    evals = evaluate_checkpoints(
        args.checkpoints,
        entries,
        refine=args.refine,
        device=args.device,
        batch_size=args.batch_size,
        progress=not args.no_progress and sys.stderr.isatty(),
        skip_bad=not args.strict,
        output_frame=None if frame.is_camera else frame,
        on_pose=collect,
        z_range_mm=shared.z_range_from_args(args),
        bin_decode=args.bin_decode,
        configure=lambda predictor: shared.apply_bin_args(predictor, args, frame),
    )
    for writer in writers.values():
        print(f"BOP results: {writer.write()[0]}", file=sys.stderr)
    skipped = evals[0].skipped
    if skipped and not evals[0].results:
        raise BinposeError(
            f"{args.data}: none of the {len(skipped)} scans in split {args.split!r} could be "
            f"evaluated; the first: {skipped[0].path}: {skipped[0].reason}"
        )
    if skipped:
        print(
            f"warning: skipped {len(skipped)} of {len(entries)} scans that could not be "
            f"evaluated (the first: {skipped[0].path}: {skipped[0].reason}); all are listed "
            "in table.md and results.json",
            file=sys.stderr,
        )
    out = args.out if args.out is not None else args.checkpoints[0].parent / f"eval_{args.split}"
    title = f"{args.data} ({args.split}{', real only' if args.real_only else ''})"
    paths = write_reports(evals, out, title=title)
    if args.json:
        print(results_json(evals))
    else:
        print(markdown_report(evals, title))
        print(f"reports: {out} ({', '.join(p.name for p in paths.values())})")
    if args.json:
        print(f"reports written to {paths['json'].parent}", file=sys.stderr)
    return 0
