"""``binpose view``: a rerun recording (and a review report) of scans, labels, predictions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from binpose._deps import require
from binpose.cli import _outputs as shared
from binpose.errors import BinposeError, DataRootError
from binpose.scans.discovery import discover
from binpose.scans.splits import make_splits

if TYPE_CHECKING:
    from binpose.viz.sources import PoseSource

DESCRIPTION = """\
Write (or stream) a rerun recording to scrub through a dataset: one step per scan on the
`scan` timeline, the scan as a 3D point cloud (invalid points dropped, thinned to
--max-points, gray by intensity) and its intensity image, the annotated bin frame and box
(box from the scene's bin.stl, else the annotated corners) in green, the file's
left-handed axes in red when the det fix changed them, the annotated corners in yellow,
and with --checkpoint / --predictions each source's frame and box in its own colour with
its symmetry-aware rotation and translation errors plotted over the scans. Units: mm;
the world is the camera frame (x right, y down, z forward).

Beside the recording it writes a review report (X.rrd -> X.md and X.csv) of the scans
that look wrong: corners that disagree with the transform (> --corner-tolerance mm),
predictions far from the annotation (> --max-rotation-error deg or
> --max-translation-error mm: a hard scan or a wrong annotation), failed predictions and
all-invalid scans.

Open the recording with `rerun review.rrd` (no display is needed to write it)."""

EPILOG = """\
examples:
  binpose view data/sim                                  # -> review.rrd, review.md, review.csv
  binpose view data/sim --checkpoint runs/exp1/gs6d-ere/best.pt --refine icp --worst 20
  binpose view VISIGRAPP_TEST --predictions --out test_review.rrd
  binpose view data/sim --checkpoint a.pt b.pt --spawn    # stream to a local viewer
  binpose view data/sim --connect 127.0.0.1:9876          # stream to a running viewer
"""

SPLITS = ("all", "train", "val")


HELP = "rerun recording of scans, annotations and predictions + a review report"
"""The one-line help of the command in ``binpose --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = shared.add_command(sub, "view", help=HELP, description=DESCRIPTION, epilog=EPILOG)
    p.add_argument("roots", nargs="+", type=Path, metavar="ROOT", help="dataset root(s)")
    _add_prediction_args(p)
    _add_sink_args(p)
    _add_selection_args(p)
    _add_threshold_args(p)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def _add_prediction_args(p: argparse.ArgumentParser) -> None:
    """Where the predicted poses come from: ``--checkpoint`` | ``--predictions``,
    ``--refine``, ``--device``."""

    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--checkpoint",
        nargs="+",
        type=Path,
        default=[],
        metavar="CKPT",
        help="checkpoint(s) whose predictions to show, each in its own colour; 'pretrained' "
        "is the model shipped with binpose (default: none)",
    )
    src.add_argument(
        "--predictions",
        action="store_true",
        help="show the prediction_scan_NNN.txt files beside the scans (default: off)",
    )
    shared.add_refine_arg(
        p, default="none", help="with --checkpoint: also show the ICP-refined pose (default: none)"
    )
    shared.add_device_arg(p, help="torch device for --checkpoint (default: cpu)")

    shared.add_bin_args(p)


def _add_sink_args(p: argparse.ArgumentParser) -> None:
    """Where the recording and the report go: ``--out``, ``--spawn``, ``--connect``,
    ``--report``."""
    sink = p.add_argument_group("where the recording goes (default: --out review.rrd)")
    sink.add_argument(
        "--out", type=Path, default=None, metavar="FILE.rrd", help="write this .rrd file"
    )
    sink.add_argument("--spawn", action="store_true", help="stream to a newly started viewer")
    sink.add_argument(
        "--connect",
        default=None,
        metavar="ADDR",
        help="stream to a running viewer: host:port or rerun+http://host:port/proxy",
    )
    p.add_argument(
        "--report",
        type=Path,
        default=None,
        metavar="BASE",
        help="report path without extension (default: beside --out, else ./review)",
    )


def _add_selection_args(p: argparse.ArgumentParser) -> None:
    """Which scans, in which order, how much of each: ``--worst``, ``--every``,
    ``--max-points``, ``--split``, ``--real-only``, ``--show-symmetric``."""
    p.add_argument(
        "--worst",
        type=int,
        default=None,
        metavar="K",
        help="log only the K worst scans, worst first: failed/all-invalid first, then by the "
        "largest rotation error over the sources, without predictions by the corner "
        "disagreement (default: all scans, by name)",
    )
    p.add_argument(
        "--every", type=int, default=1, metavar="N", help="take every N-th scan (default: 1)"
    )
    p.add_argument(
        "--max-points",
        type=int,
        default=50_000,
        metavar="N",
        help="point budget per scan (default: 50000)",
    )
    p.add_argument(
        "--split",
        choices=SPLITS,
        default="all",
        help="which scans of the roots: all, or the training roots' train / val split "
        "(entry i is val when i %% 5 == 0) (default: all)",
    )
    p.add_argument("--real-only", action="store_true", help="leave out synthetic scenes")
    p.add_argument(
        "--show-symmetric",
        action="store_true",
        help="also draw the annotation's symmetric equivalent (180 deg about the bin's z)",
    )


def _add_threshold_args(p: argparse.ArgumentParser) -> None:
    """The review report's thresholds: ``--corner-tolerance``, ``--max-rotation-error``,
    ``--max-translation-error``."""
    p.add_argument(
        "--corner-tolerance",
        type=float,
        default=5.0,
        metavar="MM",
        help="report corners further than this from the transform's box (default: 5 mm)",
    )
    p.add_argument(
        "--max-rotation-error",
        type=float,
        default=30.0,
        metavar="DEG",
        help="report predictions with a larger rotation error (default: 30 deg)",
    )
    p.add_argument(
        "--max-translation-error",
        type=float,
        default=100.0,
        metavar="MM",
        help="report predictions with a larger translation error (default: 100 mm)",
    )


def select_scans(roots: list[Path], split: str, real_only: bool) -> list[Path]:
    """Annotation paths of the chosen split of ``roots``, in the roots' sorted order."""

    if split == "all":
        entries = [e for r in roots for e in discover(r).entries]
        if real_only:
            entries = [e for e in entries if not e.synthetic]
    else:
        entries = make_splits(roots, real_only=real_only).get(split)
    if not entries:
        what = "real " if real_only else ""
        raise DataRootError(
            f"{', '.join(map(str, roots))}: no annotated {what}scans in split {split!r} "
            "(expected <root>/<scene>/scan_NNN.txt with scan_NNN_positions.exr)"
        )
    return [e.txt_path for e in entries]


def build_sources(args: argparse.Namespace) -> list[PoseSource]:
    """The prediction sources the arguments ask for (checkpoints are loaded here)."""
    from binpose.viz.sources import CheckpointSource, PredictionFileSource, source_labels

    if args.refine != "none" and not args.checkpoint:
        raise BinposeError("--refine needs --checkpoint")
    if args.predictions:
        return [PredictionFileSource()]
    if not args.checkpoint:
        return []
    from binpose.predictor import Predictor

    predictors = [
        shared.apply_bin_args(Predictor.from_checkpoint(p, device=args.device), args)
        for p in args.checkpoint
    ]
    labels = source_labels(args.checkpoint, [str(pr.config.name) for pr in predictors])
    return [
        CheckpointSource(pr, label, refine=args.refine)
        for pr, label in zip(predictors, labels, strict=True)
    ]


def run(args: argparse.Namespace) -> int:
    from binpose.viz.pipeline import ViewOptions, run_view
    from binpose.viz.review import ReviewThresholds

    require("rerun", "binpose view")  # before any scan or checkpoint is read

    shared.bin_choice(args.bin)  # an unknown --bin is refused before anything is read

    out = args.out
    if out is None and not args.spawn and args.connect is None:
        out = Path("review.rrd")
    if out is not None and out.suffix != ".rrd":
        raise BinposeError(f"--out must name a .rrd file, got {out}")
    for flag, value in (("--every", args.every), ("--max-points", args.max_points)):
        if value < 1:
            raise BinposeError(f"{flag} must be >= 1, got {value}")
    if args.worst is not None and args.worst < 1:
        raise BinposeError(f"--worst must be >= 1, got {args.worst}")
    for flag, value in (
        ("--corner-tolerance", args.corner_tolerance),
        ("--max-rotation-error", args.max_rotation_error),
        ("--max-translation-error", args.max_translation_error),
    ):
        if not value >= 0:
            raise BinposeError(f"{flag} must be >= 0, got {value}")
    if args.connect is not None:
        from binpose.viz.recording import grpc_url

        try:
            grpc_url(args.connect)
        except ValueError as exc:
            raise BinposeError(f"--connect: {exc}") from None
    thresholds = ReviewThresholds(
        corner_tolerance_mm=args.corner_tolerance,
        rotation_error_deg=args.max_rotation_error,
        translation_error_mm=args.max_translation_error,
    )
    options = ViewOptions(
        out=out,
        spawn=args.spawn,
        connect=args.connect,
        report=None if args.report is None else args.report.with_suffix(".rrd"),
        worst=args.worst,
        every=args.every,
        max_points=args.max_points,
        show_symmetric=args.show_symmetric,
        thresholds=thresholds,
        progress=not args.no_progress,
    )
    scans = select_scans(args.roots, args.split, args.real_only)
    sources = build_sources(args)
    result = run_view(scans, sources, options)
    where = [str(result.recording)] if result.recording else []
    where += ["viewer"] if args.spawn else []
    where += [args.connect] if args.connect else []
    print(
        f"logged {len(result.logged)} of {len(result.reviews)} scans to {', '.join(where)}; "
        f"{len(result.flagged)} look wrong: {result.report_markdown}, {result.report_csv}",
        file=sys.stdout,
    )
    if result.recording is not None:
        print(f"open it with: rerun {result.recording}")
    return 0
