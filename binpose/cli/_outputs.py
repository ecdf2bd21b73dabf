"""Command-line options shared by several commands, declared once: the subcommand's parser, the
checkpoint, the device, the refinement, the training precision, the output frame, BOP, the bin."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from binpose.errors import BinposeError
from binpose.pose import REFINE_MODES
from binpose.rotations.representations import BIN_DECODES
from binpose.scans.validity import check_working_range

if TYPE_CHECKING:
    from binpose.frames import OutputFrame
    from binpose.predictor import BinChoice, Predictor
    from binpose.scans.roi import Roi

CHECKPOINT_HELP = (
    "a binpose .pt file, an .onnx from binpose export, or 'pretrained' (the model shipped "
    "with binpose)"
)


def add_command(
    sub: argparse._SubParsersAction,
    name: str,
    *,
    help: str,
    description: str,
    epilog: str | None = None,
) -> argparse.ArgumentParser:
    """One subcommand's parser: ``help`` for the command list, ``description`` and
    ``epilog`` printed as written (line breaks kept) by ``--help``."""
    parser: argparse.ArgumentParser = sub.add_parser(
        name,
        help=help,
        description=description,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    return parser


def add_checkpoint_arg(p: argparse.ArgumentParser, help: str = CHECKPOINT_HELP) -> None:
    """The positional ``CHECKPOINT``."""
    p.add_argument("checkpoint", type=Path, metavar="CHECKPOINT", help=help)


def add_device_arg(
    p: argparse.ArgumentParser,
    *,
    default: str | None = "cpu",
    choices: tuple[str, ...] | None = None,
    help: str | None = None,
) -> None:
    """``--device``: the torch device (inference: any torch device string, default cpu;
    training: ``auto``, ``cpu`` or ``cuda``)."""
    text = help or f"torch device (default: {default})"
    p.add_argument("--device", default=default, choices=choices, help=text)


def add_refine_arg(p: argparse.ArgumentParser, *, default: str | None, help: str) -> None:
    """``--refine {icp,none}`` (``help`` says what it does for this command)."""

    p.add_argument("--refine", choices=REFINE_MODES, default=default, help=help)


PRECISIONS = ("auto", "fp32", "bf16")
"""``--precision`` of training: auto = bf16 autocast where bf16 is native, else fp32."""


def add_precision_arg(p: argparse.ArgumentParser, *, default: str | None, help: str) -> None:
    """``--precision {auto,fp32,bf16}`` of ``binpose train`` and ``python -m synthetic``."""
    p.add_argument("--precision", choices=PRECISIONS, default=default, help=help)


def add_frame_args(p: argparse.ArgumentParser) -> None:
    """``--extrinsic FILE`` and ``--units mm|m``."""
    p.add_argument(
        "--extrinsic",
        type=Path,
        default=None,
        metavar="FILE",
        help='camera -> robot-base transform (JSON {"T_base_cam": 4x4, "units": "mm"|"m", '
        '"frame": NAME}, or 16 numbers in mm): poses are also given in that frame',
    )
    p.add_argument(
        "--units",
        choices=("mm", "m"),
        default="mm",
        help="unit of the translations given in the output frame; m for ROS (REP 103) "
        "(default: mm)",
    )


def frame_from_args(args: argparse.Namespace) -> OutputFrame:
    """The :class:`binpose.frames.OutputFrame` the options ask for (camera, mm by default)."""
    from binpose.frames import load_extrinsic

    return load_extrinsic(args.extrinsic, args.units)


def add_bop_arg(p: argparse.ArgumentParser) -> None:
    """``--bop-csv FILE``."""
    p.add_argument(
        "--bop-csv",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the poses in the BOP toolkit's results format (camera frame, mm; "
        "score = confidence), with models_info.json and the scene-id map beside it",
    )


BIN_DECODE_HELP = (
    "how the binned heads (ids 3, 4, 13, 14) decode their class logits: soft = the "
    "softmax-weighted mean of the bin centres (binpose's default; circular for the Euler "
    "bins, so no seam at +-180 deg); argmax = the rotation paper's code: the most likely "
    "class at test time, and id 3 trained through the plain mean of the Euler bin centres "
    "over [0, 360) deg. No effect on the other heads."
)


def add_bin_decode_arg(p: argparse.ArgumentParser, *, training: bool) -> None:
    """``--bin-decode {soft,argmax}``: default ``soft`` when training, else the
    checkpoint's own (None)."""

    default = "soft" if training else None
    tail = " (default: soft)" if training else " (default: as the checkpoint was trained)"
    p.add_argument(
        "--bin-decode", choices=BIN_DECODES, default=default, help=BIN_DECODE_HELP + tail
    )


def add_z_range_arg(p: argparse.ArgumentParser) -> None:
    """``--z-range LO HI``: the scanner's working range (points outside it are dropped)."""
    p.add_argument(
        "--z-range",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        default=None,
        help="the scanner's working range on z in mm; points outside it are dropped "
        "(default: 458 2118, the PhoXi range)",
    )


def z_range_from_args(args: argparse.Namespace) -> tuple[float, float]:
    """The validated ``--z-range`` (mm), or the PhoXi range.

    Raises:
        BinposeError: not ``0 <= LO < HI``.
    """

    try:
        return check_working_range(args.z_range)
    except ValueError as exc:
        raise BinposeError(f"--z-range: {exc}") from None


def add_bin_args(p: argparse.ArgumentParser, *, roi: bool = True, fill: bool = True) -> None:
    """``--bin NAME|FILE.stl|auto``, (``fill``) ``--fill-grid RxC`` and (``roi``) ``--roi``."""
    p.add_argument(
        "--bin",
        default=None,
        metavar="NAME|FILE.stl|auto",
        help="the bin to align and verify: a catalogue bin (binpose bins list), a mesh file "
        "(bin frame, mm), or auto (try every catalogue bin, keep the best-verified); "
        "overrides the scene's bin.stl (default: the scene's bin.stl, else the grey box)",
    )
    if fill:
        p.add_argument(
            "--fill-grid",
            default=None,
            metavar="RxC",
            help="rows x columns of the fill-level grid, at most 10x10 (default 3x3)",
        )
    if roi:
        p.add_argument(
            "--roi",
            default=None,
            metavar="x0,y0,x1,y1|x0,y0,z0,x1,y1,z1",
            help="a region of interest: an image rectangle (pixels) or a box in the output "
            "frame (camera mm, or the --extrinsic frame in --units); points outside it are "
            "ignored by the network and the refinement",
        )


def bin_choice(ref: str | None) -> BinChoice:
    """The :class:`~binpose.refine.BinModel` (or, for ``auto``, the list of every
    catalogue bin's) that ``--bin REF`` names; None for None.

    Raises:
        BinposeError: an unknown name (listing the known ones) or an unusable file.
    """
    if ref is None:
        return None
    from binpose.bins.catalogue import AUTO, BinCatalogue, resolve_bin

    if str(ref).strip().lower() == AUTO:
        return [b.model() for b in BinCatalogue().bins()]
    return resolve_bin(ref).model()


def apply_bin_args(
    predictor: Predictor, args: argparse.Namespace, frame: OutputFrame | None = None
) -> Predictor:
    """Set ``--bin``, ``--fill-grid`` and ``--roi`` as the predictor's defaults."""
    from binpose.bins.fill import parse_grid
    from binpose.scans.roi import parse_roi

    grid: tuple[int, int] | None = None
    if getattr(args, "fill_grid", None) is not None:
        try:
            grid = parse_grid(args.fill_grid)
        except ValueError as exc:
            raise BinposeError(f"--fill-grid: {exc}") from None
    roi_text = getattr(args, "roi", None)
    roi = None if roi_text is None else parse_roi(roi_text, frame)
    defaults: dict[str, BinChoice | Roi | tuple[int, int]] = {
        "bin_model": bin_choice(args.bin),
        "roi": roi,
    }
    if grid is not None:
        defaults["fill_grid"] = grid
    return predictor.set_defaults(**defaults)
