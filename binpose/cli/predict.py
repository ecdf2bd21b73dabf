"""``binpose predict``: the bin pose of each scan, printed and written beside the scan."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from binpose.cli import _outputs as shared
from binpose.errors import BinposeError, ScanFormatError
from binpose.io_utils import atomic_write_text
from binpose.scans import (
    MissingSizeError,
    collect_scan_paths,
    parse_size,
    read_any_scan,
    write_prediction,
)

if TYPE_CHECKING:
    from collections.abc import Iterable

    from binpose.frames import OutputFrame
    from binpose.pose import Pose

DESCRIPTION = """\
Estimate the bin's 6D pose in each scan with a checkpoint. SCAN is a scan's annotation
scan_NNN.txt or its positions EXR (no annotation needed; any name, R/G/B or X/Y/Z
channels), a NumPy .npy/.npz ((H, W, 3) XYZ mm or (H, W, 4) XYZ + intensity), an organised
PCL .pcd or PhoXi .ply point cloud (--size WxH when the file does not say its size), or a
folder: every scan in it. Prints the
rotation matrix (bin -> camera), the quaternion (x y z w), the translation in mm (camera
frame), the symmetric equivalent (R @ diag(-1, -1, 1) for a rectangular bin) and the
timing; writes prediction_scan_NNN.txt beside each scan in the dataset's 16-number format
unless --no-write (--out DIR writes them, and predictions.json, to DIR instead).

Outputs for a cell: --extrinsic FILE (camera -> robot base) and --units m (ROS, REP 103)
add the pose in that frame and unit (JSON: "output", with its "frame" and "units"; the
top-level fields stay in the camera frame, mm, and say so); --bop-csv FILE writes the
poses in the BOP toolkit's results format with models_info.json beside it.

With --refine icp (the default) the network's pose, its symmetric twin and the pose
turned by 90 degrees about the bin's z axis are refined by point-to-plane ICP against the
bin model (the scene's bin.stl, else the checkpoint's box, else the grey-box dimensions),
and the candidate the scan verifies best is kept (the network's own pose among them).

Every final pose is verified against its scan (the bin model rendered into the scan's
pixel grid: pixels on the model's surface, pixels where the scanner saw through the
model) and gets a calibrated confidence in [0, 1] (the probability that it is within
5 deg and 10 mm) and a verified flag (confidence at or above the calibration's threshold,
chosen for 99.5 % precision on held-out scans). Act on verified poses; have the others
looked at.

Points that cannot be measurements (non-finite, z <= 0, outside the working range
--z-range, by default the PhoXi range 458..2118 mm) are dropped; a scan left with too few
points is refused with a one-line error that counts them.
"""

EPILOG = """\
examples:
  binpose predict runs/exp1/gs6d-ere/best.pt data/sim/scene_000/scan_003.txt
  binpose predict best.pt scans/*/scan_*_positions.exr --refine icp --json --no-write
  binpose predict pretrained phoxi_frames/ --out results/ --bop-csv results/bop.csv
  binpose predict pretrained frame.ply --size 2064x1544 --extrinsic cell.json --units m
"""


HELP = "estimate the bin pose in scans: refined, verified, with a confidence"
"""The one-line help of the command in ``binpose --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = shared.add_command(sub, "predict", help=HELP, description=DESCRIPTION, epilog=EPILOG)
    shared.add_checkpoint_arg(p)
    p.add_argument(
        "scans",
        nargs="+",
        type=Path,
        metavar="SCAN",
        help="a scan file (.txt/.exr of the dataset, any .exr, .npy/.npz, organised .pcd/.ply) "
        "or a folder (every scan in it)",
    )
    p.add_argument(
        "--size",
        type=_size,
        default=None,
        metavar="WxH",
        help="width x height of PLY/PCD point clouds that do not say it (one point per pixel, "
        "row-major)",
    )
    shared.add_refine_arg(
        p,
        default="icp",
        help="icp: refine the hypotheses and keep the best-verified pose; none: the network's "
        "pose as it is (still verified) (default: icp)",
    )
    shared.add_z_range_arg(p)
    p.add_argument("--json", action="store_true", help="print a JSON list of poses")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="write the prediction files to DIR/<scan folder>/ and all poses to "
        "DIR/predictions.json instead of beside the scans (for read-only datasets)",
    )
    p.add_argument(
        "--no-write", action="store_true", help="do not write prediction_scan_NNN.txt files"
    )
    shared.add_bin_args(p)
    shared.add_frame_args(p)
    shared.add_bop_arg(p)
    shared.add_device_arg(p)
    p.set_defaults(func=run)


def _size(text: str) -> tuple[int, int]:
    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _fmt_matrix(M: Iterable[Iterable[float]], indent: str = "    ") -> str:
    """A matrix's rows, one per line, signed with 6 decimals."""
    return "\n".join(indent + " ".join(f"{v:+.6f}" for v in row) for row in M)


def _human(pose: Pose, written: Path | None, frame: OutputFrame) -> str:
    q = pose.quaternion_xyzw
    t = pose.t_cam_bin_mm
    lines = [
        f"{pose.path}",
        "  rotation (bin -> camera):",
        _fmt_matrix(pose.R_cam_bin),
        f"  quaternion (x y z w): {q[0]:+.6f} {q[1]:+.6f} {q[2]:+.6f} {q[3]:+.6f}",
        f"  translation (mm):     {t[0]:.2f} {t[1]:.2f} {t[2]:.2f}",
        "  symmetric equivalent:",
        _fmt_matrix(pose.symmetric_equivalent),
    ]
    if not frame.is_camera:
        out = frame.pose_dict(pose.T_cam_bin)
        qo, to = out["quaternion_xyzw"], out["translation"]
        lines += [
            f"  in frame {out['frame']} ({out['units']}):",
            _fmt_matrix(out["rotation_matrix"]),
            f"  quaternion (x y z w): {qo[0]:+.6f} {qo[1]:+.6f} {qo[2]:+.6f} {qo[3]:+.6f}",
            f"  translation ({out['units']}): " + " ".join(f"{v:.6g}" for v in to),
        ]
    state = "VERIFIED" if pose.verified else "NOT VERIFIED (have it looked at)"
    lines.append(f"  confidence: {pose.confidence:.3f}  {state}")
    if pose.unverified_reason:
        lines.append(f"  not verified: {pose.unverified_reason}")
    if pose.calibration and not pose.calibration.get("fitted_for_this_model"):
        lines.append(
            "  (the confidence uses binpose's default calibration, fitted for the shipped "
            "model: fit this model's with binpose calibrate)"
        )
    if pose.refinement is not None:
        lines.append(f"  refinement: {pose.refinement.reason}")
    if pose.bin is not None:
        size = " x ".join(f"{v:g}" for v in pose.bin["size_mm"])
        lines.append(f"  bin: {pose.bin['name']} ({size} mm, {pose.bin['source']})")
        for tried in pose.bin.get("auto") or []:
            conf = tried["confidence"]
            lines.append(
                f"    tried {tried['name']}: confidence "
                f"{'n/a' if conf is None else f'{conf:.3f}'}, verified {tried['verified']}"
            )
    fill = pose.fill
    if fill is not None:
        if fill["level"] is None:
            lines.append("  fill: unknown (too little of the bin's floor region in view)")
        else:
            flags = [n for n in ("empty", "overfilled") if fill[n]]
            lines.append(
                f"  fill: level {fill['level']:.2f} of the inner depth"
                + (f" ({', '.join(flags)})" if flags else "")
            )
    dropped = pose.dropped_pixels or {}
    if dropped.get("total"):
        lines.append(
            f"  dropped pixels: {dropped['total']} (non-finite {dropped['non_finite']}, "
            f"z <= 0 {dropped['z_not_positive']}, outside the working range "
            f"{dropped['out_of_range']})"
        )
    tm = pose.timing_ms
    lines.append(
        f"  timing (ms): preprocess {tm['preprocess']:.1f}, inference {tm['inference']:.1f}, "
        f"refine {tm['refine']:.1f}, total {tm['total']:.1f}"
    )
    if written is not None:
        lines.append(f"  written: {written}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from binpose.bop import BinBopWriter
    from binpose.predictor import Predictor

    z_range = shared.z_range_from_args(args)
    frame = shared.frame_from_args(args)
    shared.bin_choice(args.bin)  # an unknown --bin is refused before any scan or model is read
    paths = collect_scan_paths(args.scans)
    predictor = Predictor.from_checkpoint(args.checkpoint, device=args.device, refine=args.refine)
    shared.apply_bin_args(predictor, args, frame)
    bop = None if args.bop_csv is None else BinBopWriter(args.bop_csv)
    results = []
    # a progress bar when a folder was given (on stderr, so --json stays clean)
    many = any(Path(p).is_dir() for p in args.scans) and sys.stderr.isatty()
    skipped: list[str] = []
    for path in tqdm(paths, desc="predict", unit="scan", disable=not many, leave=False):
        try:
            try:
                scan = read_any_scan(path, size=args.size, z_range_mm=z_range)
            except MissingSizeError as exc:
                raise ScanFormatError(exc.path, f"{exc.message}; give --size WxH") from None
            pose = predictor.predict(scan)
        except ScanFormatError as exc:
            if len(paths) == 1:
                raise
            # one bad file of many: say so, keep the others
            print(f"warning: skipped {exc}", file=sys.stderr)
            skipped.append(str(path))
            continue
        written = None
        if not args.no_write:
            written = write_prediction(scan.path, pose.T_cam_bin, out_dir=args.out)
        if bop is not None:
            bop.add(scan.path, pose, predictor.model_used(scan, pose), predictor.symmetry)
        d = pose.to_dict(frame)
        d["path"] = str(path)
        d["prediction_path"] = None if written is None else str(written)
        results.append(d)
        if not args.json:
            print(_human(pose, written, frame), flush=True)
    if not results:
        raise BinposeError(f"none of the {len(paths)} scans could be used (see the warnings)")
    if skipped:
        print(f"warning: skipped {len(skipped)} of {len(paths)} scans", file=sys.stderr)
    if args.json:
        json.dump(results, sys.stdout, indent=2)
        sys.stdout.write("\n")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "predictions.json", json.dumps(results, indent=2) + "\n")
    if bop is not None:
        print(f"BOP results: {bop.write()[0]}", file=sys.stderr)
    return 0
