"""``binpose data simulate``: write a simulated dataset root in the bin dataset's format."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from binpose.cli import _outputs as shared
from binpose.errors import BinposeError
from data_tools.simulator import ScannerModel, simulate_dataset
from data_tools.simulator.presets import PRESETS
from data_tools.simulator.prior import CameraPrior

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
range 458..2118 mm. Scanner poses: by default (--pose-prior legacy) bins face the scanner
(tilt <= 40 deg) 800..1800 mm away, wholly in view; --pose-prior real resamples the real
dataset's train/val poses (../shared/real-annotations; bins partly out of view down to
half), --pose-prior wide draws 590..2000 mm and tilts up to 60 deg. The real-train and
cond-* presets add full, drafted, flanged, dark and odd-sized bins, pads, walls and other
scanners; --at-real-poses test renders the real test poses (measurement only).

To exercise the whole loader, a share of the real-like annotations is left-handed
(det = -1, fixed by the reader) and a share is written as failed annotations
scan_NNN_bad.txt (deliberately wrong; discovery skips them).

The same arguments and --seed give identical arrays. Examples:
  binpose data simulate --out data/sim --scenes 6 --scans-per-scene 12
  binpose data simulate --out data/real --preset real-train --scenes 50 --width 258 --height 193
  binpose data simulate --out data/real-test --at-real-poses test --width 258 --height 193
  binpose data check data/sim"""


HELP = "write a simulated dataset root in the bin dataset's format"
"""The one-line help of the command in ``binpose --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = shared.add_command(sub, "simulate", help=HELP, description=DESCRIPTION)
    _add_layout_arguments(p)
    _add_share_arguments(p)
    _add_scene_arguments(p)
    _add_noise_arguments(p)
    _add_switches(p)
    p.set_defaults(func=run)


def _add_layout_arguments(p: argparse.ArgumentParser) -> None:
    """The root, its size (scenes x scans, pixels) and the seed."""
    p.add_argument("--out", type=Path, required=True, help="the dataset root to create")
    p.add_argument(
        "--scenes",
        type=int,
        default=None,
        metavar="N",
        help="scene folders (default: 6; with --at-real-poses, at most N of the real scenes)",
    )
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
        choices=tuple(PRESETS),
        default=None,
        help="named generator settings (data_tools/simulator/presets.py): real-train and "
        "real-train-dr (the real cells' recipe: the real pose prior, bins partly out of "
        "view, full, drafted and flanged bins, sizes beyond the classes, -dr: other "
        "scanners and noise), cond-* (one held-out condition each: partial, near, far, "
        "steep, full, tapered, flanged, dark, scanner, sizes), recipe-train and held-out "
        "(the first model's legacy data); explicit options override the preset's",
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
        default=None,
        metavar="J",
        help="relative random change of each bin extent (default: 0.1, or the preset's; 0: "
        "exact classes)",
    )
    p.add_argument(
        "--bin",
        action="append",
        default=None,
        metavar="NAME",
        help="a catalogue bin (binpose bins list: a built-in class or a --size bin) to draw "
        "exactly, without size jitter (repeatable; scenes cycle through them; overrides "
        "--bin-class)",
    )
    p.add_argument(
        "--max-tilt",
        type=float,
        default=40.0,
        metavar="DEG",
        help="largest angle between the bin's z axis and the view ray, < 60 (default: 40)",
    )
    p.add_argument(
        "--pose-prior",
        choices=("legacy", "real", "wide"),
        default=None,
        help="where the scanner stands: legacy (800..1800 mm around 1200, tilt <= --max-tilt, "
        "the whole bin in view; the default without a preset), real (resampled from the real "
        "dataset's train/val poses in ../shared/real-annotations or $BINPOSE_REAL_ANNOTATIONS; "
        "bins partly out of view down to half), wide (590..2000 mm, tilt <= 60 deg)",
    )
    p.add_argument(
        "--at-real-poses",
        choices=("test", "train_val"),
        default=None,
        metavar="SPLIT",
        help="one scene per real PhoXi scene of the real annotations' SPLIT (test or "
        "train_val), its bin class exactly, one scan at each annotated pose (the held-out "
        "root 'at the real test poses'; measurement only, never train on it); --scenes "
        "then caps the scenes, and --scans-per-scene, the shares and the pose options do "
        "not apply",
    )
    p.add_argument(
        "--focal-scale-range",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="other scanners: each scene scales the focal length by a factor in [LO, HI], "
        "e.g. 0.6 1.7 (default: the PhoXi's)",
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
    args.scenes_given = args.scenes is not None
    if args.scenes is None:
        args.scenes = 6

    preset = PRESETS[args.preset] if args.preset else {}

    def pick(value: Any, key: str, default: Any) -> Any:
        """An explicit option, else the preset's value, else the built-in default."""
        return value if value is not None else preset.get(key, default)

    if args.no_noise and args.noise_scale not in (None, 1.0):
        raise BinposeError("--noise-scale and --no-noise contradict each other")
    if args.no_noise and args.noise_scale_range is not None:
        raise BinposeError("--noise-scale-range and --no-noise contradict each other")
    if args.at_real_poses is not None:
        return _run_at_real_poses(args)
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
        size_jitter=float(pick(args.size_jitter, "size_jitter", 0.1)),
        max_tilt_deg=args.max_tilt,
        distance_mm=tuple(pick(args.distance, "distance_mm", (800.0, 1800.0))),
        scanner=scanner,
        noise_scale_range=pick(
            None if args.noise_scale_range is None else tuple(args.noise_scale_range),
            "noise_scale_range",
            None,
        ),
        pose_prior=(
            CameraPrior(kind=args.pose_prior)
            if args.pose_prior is not None
            else preset.get("pose_prior")
        ),
        variety=preset.get("variety"),
        random_size_share=preset.get("random_size_share", 0.0),
        random_length_mm=preset.get("random_length_mm", (300.0, 760.0)),
        draft_share=preset.get("draft_share", 0.0),
        draft_deg=preset.get("draft_deg", (0.0, 8.0)),
        flange_share=preset.get("flange_share", 0.0),
        bin_specs=_catalogue_specs(args.bin),
        focal_scale_range=pick(
            None if args.focal_scale_range is None else tuple(args.focal_scale_range),
            "focal_scale_range",
            None,
        ),
        overwrite=args.overwrite,
        progress=not (args.quiet or args.json),
    )
    return _report(args, summary)


def _catalogue_specs(names: list[str] | None) -> tuple[Any, ...]:
    """The shapes of the ``--bin`` catalogue bins (built-in classes and --size bins; a
    mesh-only bin has no shape the simulator can draw)."""
    if not names:
        return ()
    from binpose.bins.catalogue import BinCatalogue

    catalogue, specs = BinCatalogue(), []
    for name in names:
        entry = catalogue.get(name)
        if entry.spec is None:
            raise BinposeError(
                f"--bin {name}: a bin added from a mesh (--stl) cannot be simulated; "
                "add it by its --size, or use a built-in class"
            )
        specs.append(entry.spec)
    return tuple(specs)


def _run_at_real_poses(args: argparse.Namespace) -> int:
    """``--at-real-poses SPLIT``: the root at the real annotated poses."""
    from data_tools.simulator.replay import simulate_at_real_poses

    if args.preset is not None:
        raise BinposeError(
            "--at-real-poses takes no --preset (the poses and bins are the real ones)"
        )
    scanner = ScannerModel.ideal() if args.no_noise else ScannerModel()
    if args.noise_scale not in (None, 1.0):
        scanner = scanner.with_noise_scale(float(args.noise_scale))
    summary = simulate_at_real_poses(
        args.out,
        split=args.at_real_poses,
        width=args.width,
        height=args.height,
        seed=args.seed,
        scanner=scanner,
        max_scenes=args.scenes if args.scenes_given else None,
        overwrite=args.overwrite,
        progress=not (args.quiet or args.json),
    )
    return _report(args, summary)


def _report(args: argparse.Namespace, summary: Any) -> int:
    """Print what was written (one JSON object with --json)."""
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
