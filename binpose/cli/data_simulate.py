"""``binpose data simulate``: write a simulated dataset root in the bin dataset's format."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

DESCRIPTION = """\
Simulate a PhoXi-class structured-light scanner looking at industrial bins and write a
dataset root in the bin dataset's exact format: one folder per scene with bin.stl (the
bin's mesh, mm, bin frame) and per scan scan_NNN_positions.exr (XYZ per pixel, camera
frame, mm, invalid = 0), scan_NNN_intensitymap.png (real-like) or scan_NNN_colors.png plus
the 'synthetic' flag file (synthetic-like scenes) and the annotation scan_NNN.txt (the
ground-truth bin -> camera transform, column-major, and for real-like scans the 8 corners
of the bin's bounding box).

The scenes: open bins with ~15 mm walls of the six size classes of the real data (sizes
jittered), rims and handle cut-outs, on a floor or a pallet, with boxes, a second bin and
items inside as clutter. The scanner: 2064x1544 pinhole (f = 2362 px) scaled to
--width x --height, a projector 350 mm beside the camera (its shadows are invalid pixels),
noise growing with distance and incidence, dropouts on steep or dark surfaces, working
range 458..2118 mm. Bins face the scanner (tilt <= 40 deg) 800..1800 mm away.

To exercise the whole loader, a share of the real-like annotations is left-handed
(det = -1, fixed by the reader) and a share is written as failed annotations
scan_NNN_bad.txt (deliberately wrong; discovery skips them).

The same arguments and --seed give identical arrays. Example:
  binpose data simulate --out data/sim --scenes 6 --scans-per-scene 12
  binpose data check data/sim"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="write a simulated dataset root in the bin dataset's format",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_layout_arguments(p)
    _add_share_arguments(p)
    _add_scene_arguments(p)
    _add_noise_arguments(p)
    _add_switches(p)
    p.set_defaults(func=run)


def _add_layout_arguments(p: argparse.ArgumentParser) -> None:
    """The root, its size (scenes x scans, pixels) and the seed."""
    p.add_argument("--out", type=Path, required=True, help="the dataset root to create")
    p.add_argument("--scenes", type=int, default=6, metavar="N", help="scene folders (default: 6)")
    p.add_argument(
        "--scans-per-scene",
        type=int,
        default=12,
        metavar="M",
        help="scans per scene, <= 1000 (default: 12)",
    )
    p.add_argument(
        "--width",
        type=int,
        default=516,
        metavar="W",
        help="image width in pixels (default: 516, 1/4 of 2064)",
    )
    p.add_argument(
        "--height",
        type=int,
        default=386,
        metavar="H",
        help="image height in pixels (default: 386, 1/4 of 1544)",
    )
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default: 0)")


def _add_share_arguments(p: argparse.ArgumentParser) -> None:
    """The preset, and the shares of synthetic scenes, left-handed and _bad annotations."""
    p.add_argument(
        "--preset",
        choices=("recipe-train", "held-out"),
        default=None,
        help="generator settings of the training recipe: recipe-train (what the pretrained "
        "model was trained on: five bin classes, real-like scans) or held-out (its test of "
        "generalisation: the golden_bin class absent from training, noise x1.5, a narrower "
        "distance range 900..1700 mm); explicit options override the preset's",
    )
    p.add_argument(
        "--synthetic-share",
        type=float,
        default=None,
        metavar="S",
        help="share of scenes written synthetic-like (default: 0.333)",
    )
    p.add_argument(
        "--left-handed-share",
        type=float,
        default=0.33,
        metavar="S",
        help="share of real-like scans annotated left-handed, det = -1 (default: 0.33, "
        "as 157/481 in the real data)",
    )
    p.add_argument(
        "--bad-share",
        type=float,
        default=0.05,
        metavar="S",
        help="share of real-like scans written as failed scan_NNN_bad.txt (default: 0.05)",
    )


def _add_scene_arguments(p: argparse.ArgumentParser) -> None:
    """The bins and where they stand."""
    p.add_argument(
        "--bin-class",
        action="append",
        default=None,
        metavar="NAME",
        help="bin size class to use (repeatable; scenes cycle through them; default: all of "
        "grey_box, small_white_basket, large_wooden_box, golden_bin, small_grey_basket, carton)",
    )
    p.add_argument(
        "--size-jitter",
        type=float,
        default=0.1,
        metavar="J",
        help="relative random change of each bin extent (default: 0.1; 0: exact classes)",
    )
    p.add_argument(
        "--max-tilt",
        type=float,
        default=40.0,
        metavar="DEG",
        help="largest angle between the bin's z axis and the view ray, < 60 (default: 40)",
    )
    p.add_argument(
        "--distance",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="range of the bin's distance from the camera, mm; drawn around 1200 mm +-20 %% "
        "and kept inside it (default: 800 1800)",
    )


def _add_noise_arguments(p: argparse.ArgumentParser) -> None:
    """The scanner's random errors."""
    p.add_argument(
        "--noise-scale",
        type=float,
        default=None,
        metavar="S",
        help="multiply the scanner's random errors (depth noise, speckle dropouts, "
        "intensity noise) by S, e.g. 1.5 for a noisier scanner than trained on (default: 1)",
    )
    p.add_argument(
        "--noise-scale-range",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="domain randomisation: each scene scales the scanner's random errors by a "
        "factor drawn uniformly in [LO, HI] (on top of --noise-scale; default: off)",
    )


def _add_switches(p: argparse.ArgumentParser) -> None:
    """On/off switches: clutter, noise, overwriting, output."""
    p.add_argument(
        "--no-clutter",
        action="store_true",
        help="only floor and bin: no pallet, boxes, second bin or items (default: clutter)",
    )
    p.add_argument(
        "--no-noise",
        action="store_true",
        help="ideal scanner: no depth noise, no random or weak-return dropouts (projector "
        "shadows and the working range stay; default: the noisy scanner)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a non-empty --out, replacing its sim*_* scene folders",
    )
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from binpose.errors import BinposeError
    from data_tools.simulator import ScannerModel, simulate_dataset
    from data_tools.simulator.presets import PRESETS

    preset = PRESETS[args.preset] if args.preset else {}

    def pick(value: Any, key: str, default: Any) -> Any:
        """An explicit option, else the preset's value, else the built-in default."""
        return value if value is not None else preset.get(key, default)

    if args.no_noise and args.noise_scale not in (None, 1.0):
        raise BinposeError("--noise-scale and --no-noise contradict each other")
    if args.no_noise and args.noise_scale_range is not None:
        raise BinposeError("--noise-scale-range and --no-noise contradict each other")
    # --no-noise (explicit) wins over a preset's noise scale
    noise_scale = 1.0 if args.no_noise else float(pick(args.noise_scale, "noise_scale", 1.0))
    scanner = ScannerModel.ideal() if args.no_noise else ScannerModel()
    if noise_scale != 1.0:
        try:
            scanner = scanner.with_noise_scale(noise_scale)
        except ValueError as exc:
            raise BinposeError(f"--noise-scale: {exc}") from None
    summary = simulate_dataset(
        args.out,
        scenes=args.scenes,
        scans_per_scene=args.scans_per_scene,
        width=args.width,
        height=args.height,
        seed=args.seed,
        synthetic_share=pick(args.synthetic_share, "synthetic_share", 1 / 3),
        left_handed_share=args.left_handed_share,
        bad_share=args.bad_share,
        clutter=not args.no_clutter,
        bin_classes=pick(args.bin_class, "bin_classes", None),
        size_jitter=args.size_jitter,
        max_tilt_deg=args.max_tilt,
        distance_mm=tuple(pick(args.distance, "distance_mm", (800.0, 1800.0))),
        scanner=scanner,
        noise_scale_range=None if args.noise_scale_range is None else tuple(args.noise_scale_range),
        overwrite=args.overwrite,
        progress=not (args.quiet or args.json),
    )
    if args.json:
        print(json.dumps(summary.to_dict(), indent=2))
        return 0
    print(
        f"wrote {summary.scans} scans ({summary.real_scans} real-like, "
        f"{summary.synthetic_scans} synthetic-like) in {len(summary.scenes)} scenes to "
        f"{summary.root} in {summary.seconds:.1f} s"
    )
    print(
        f"  {summary.width}x{summary.height} px, mean valid share "
        f"{summary.valid_fraction:.2f}; {len(summary.left_handed)} left-handed and "
        f"{len(summary.bad)} _bad annotations"
    )
    for s in summary.scenes:
        kind = "synthetic" if s.synthetic else "real-like"
        print(f"  {s.dir.name:28s} {kind:9s} {len(s.scans):4d} scans  valid {s.valid_fraction:.2f}")
    return 0
