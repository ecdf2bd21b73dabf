"""Command-line options shared by several commands: the checkpoint, the output frame, BOP."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

CHECKPOINT_HELP = (
    "a binpose .pt file, an .onnx from binpose export, or 'pretrained' (the model shipped "
    "with binpose)"
)


def add_checkpoint_arg(p: argparse.ArgumentParser, help: str = CHECKPOINT_HELP) -> None:
    """The positional ``CHECKPOINT``."""
    p.add_argument("checkpoint", type=Path, metavar="CHECKPOINT", help=help)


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


def frame_from_args(args: argparse.Namespace) -> Any:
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
    from binpose.rotations.representations import BIN_DECODES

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
    from binpose.errors import BinposeError
    from binpose.scans.validity import check_working_range

    try:
        return check_working_range(args.z_range)
    except ValueError as exc:
        raise BinposeError(f"--z-range: {exc}") from None
