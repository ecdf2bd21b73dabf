"""The ``binpose`` command line: one entry point, one module per subcommand.

Each module in :data:`COMMAND_MODULES` exposes ``register(subparsers)`` that adds its
parser and sets ``func`` (called with the parsed namespace, returns an exit code). The
modules import heavy libraries inside ``func`` only, so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from binpose import __version__
from binpose._lazy import import_present
from binpose.errors import BinposeError

COMMAND_MODULES = (
    "binpose.cli.demo",
    "binpose.cli.data",
    "binpose.cli.bins",
    "binpose.cli.train",
    "binpose.cli.evaluate",
    "binpose.cli.calibrate",
    "binpose.cli.predict",
    "binpose.cli.view",
    "binpose.cli.serve",
    "binpose.cli.export",
)

DESCRIPTION = """\
binpose estimates the 6D pose (rotation + translation, camera frame, mm) of industrial
bins from structured scans in the format of the public bin dataset of Gajdosech et al.
(scan_NNN_positions.exr + scan_NNN_intensitymap.png + scan_NNN.txt).

Typical flow:
  binpose data simulate --out data/sim      # or bring your own scans
  binpose data check data/sim
  binpose train data/sim --out runs/exp1
  binpose evaluate runs/exp1/*/best.pt --data data/sim --split val
  binpose calibrate runs/exp1/binsym9d-l2/best.pt --data data/calib
  binpose bins add my_crate --size 600 400 300   # the bin in your cell
  binpose predict runs/exp1/gs6d-ere/best.pt path/to/scan_000.txt --bin my_crate
  binpose serve --checkpoint runs/exp1/gs6d-ere/best.pt
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="binpose",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"binpose {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in import_present(COMMAND_MODULES):  # a subcommand not built is skipped
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        return int(args.func(args) or 0)
    except BinposeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
