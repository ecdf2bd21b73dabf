"""``binpose bins``: the bin catalogue (add, list, show, remove)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from binpose.cli import _outputs as shared
from binpose.errors import BinposeError

DESCRIPTION = """\
The bin catalogue: the bins --bin names on predict, evaluate, view, calibrate and serve
(and POST /predict?bin=NAME). Refinement and verification align the named bin's mesh to
the scan; without --bin a scan is aligned to its scene's bin.stl, else the grey box.

Built in (read-only): the dataset's six bin classes, grey_box, small_white_basket,
large_wooden_box, golden_bin, small_grey_basket and carton (the meshes the simulator draws).
Your own bins are added from a mesh (--stl) or as an open box by its outer size (--size).

Bin frame of every bin: x along the long side, y along the short side, z out of the
opening, origin on the bin's vertical (symmetry) axis, millimetres. A --size bin's origin
is the centre of its outer box. A mesh in metres, with its opening down, with x along the
short side or with its origin off the axis is refused with a message saying so.

The catalogue lives in the folder $BINPOSE_BINS names, else in the user's data folder
(binpose bins list prints where); every write is atomic.
"""

EPILOG = """\
examples:
  binpose bins add my_crate --size 600 400 300 --wall 12 --draft 3 --lip 10
  binpose bins add blue_klt --stl klt_6428.stl
  binpose bins list
  binpose bins show my_crate --json
  binpose predict pretrained scan_000.txt --bin my_crate
  binpose bins remove my_crate
"""


HELP = "the bin catalogue: add your bins (mesh or size), list, show, remove"
"""The one-line help of the command in ``binpose --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = shared.add_command(sub, "bins", help=HELP, description=DESCRIPTION, epilog=EPILOG)

    def usage(_args: argparse.Namespace) -> int:
        """``binpose bins`` without an action: the help, exit status 2."""
        p.print_help()
        return 2

    p.set_defaults(func=usage)
    cmds = p.add_subparsers(dest="bins_command", metavar="ACTION")

    add = cmds.add_parser(
        "add",
        help="add a bin from a mesh (--stl) or as an open box (--size L W H)",
        description="Add a bin to the catalogue: a mesh in the bin frame in mm (--stl), or "
        "an open box of outer length x width x height mm (--size; its STL is written "
        "into the catalogue).",
    )
    add.add_argument("name", help="the bin's name: lower-case letters, digits, '_', '-'")
    how = add.add_mutually_exclusive_group(required=True)
    how.add_argument("--stl", type=Path, metavar="FILE", help="a mesh (STL, bin frame, mm)")
    how.add_argument(
        "--size",
        type=float,
        nargs=3,
        metavar=("L", "W", "H"),
        help="outer length, width, height of an open box, mm (length >= width)",
    )
    add.add_argument("--wall", type=float, default=15.0, metavar="MM", help="wall (default 15)")
    add.add_argument("--floor", type=float, default=15.0, metavar="MM", help="floor (default 15)")
    add.add_argument(
        "--draft", type=float, default=0.0, metavar="DEG", help="wall draft, 0-10 (default 0)"
    )
    add.add_argument(
        "--lip",
        type=float,
        default=0.0,
        metavar="MM",
        help="a rim band this wide round the opening, 15 mm high (default 0: none)",
    )
    add.set_defaults(func=run_add)

    ls = cmds.add_parser("list", help="every bin: built-in classes, then yours")
    ls.add_argument("--json", action="store_true", help="print JSON")
    ls.set_defaults(func=run_list)

    show = cmds.add_parser("show", help="one bin's size, source and file")
    show.add_argument("name")
    show.add_argument("--json", action="store_true", help="print JSON")
    show.set_defaults(func=run_show)

    rm = cmds.add_parser("remove", help="remove one of your bins")
    rm.add_argument("name")
    rm.set_defaults(func=run_remove)


def _describe(b: object) -> str:
    d = b.to_dict()  # type: ignore[attr-defined]
    size = " x ".join(f"{v:g}" for v in d["size_mm"])
    where = f"  {d['file']}" if "file" in d else ""
    return f"{d['name']:<22} {d['source']:<9} {size} mm{where}"


def run_add(args: argparse.Namespace) -> int:
    from binpose.bins.catalogue import BinCatalogue

    cat = BinCatalogue()
    if args.stl is not None:
        box_defaults = {"wall": 15.0, "floor": 15.0, "draft": 0.0, "lip": 0.0}
        given = [f"--{k}" for k, v in box_defaults.items() if getattr(args, k) != v]
        if given:
            raise BinposeError(f"{', '.join(given)} describe a --size box, not an --stl mesh")
        b = cat.add_stl(args.name, args.stl)
    else:
        try:
            b = cat.add_size(
                args.name, tuple(args.size), args.wall, args.floor, args.draft, args.lip
            )
        except ValueError as exc:
            raise BinposeError(f"bin {args.name!r}: {exc}") from exc
    print(f"added {_describe(b)}")
    return 0


def run_list(args: argparse.Namespace) -> int:
    from binpose.bins.catalogue import BinCatalogue

    cat = BinCatalogue()
    bins = cat.bins()
    if args.json:
        print(
            json.dumps({"folder": str(cat.folder), "bins": [b.to_dict() for b in bins]}, indent=2)
        )
        return 0
    print(f"bin catalogue: {cat.folder}")
    for b in bins:
        print(f"  {_describe(b)}")
    return 0


def run_show(args: argparse.Namespace) -> int:
    from binpose.bins.catalogue import BinCatalogue

    b = BinCatalogue().get(args.name)
    if args.json:
        print(json.dumps(b.to_dict(), indent=2))
        return 0
    d = b.to_dict()
    print(_describe(b))
    for key in ("params", "added"):
        if key in d:
            print(f"  {key}: {d[key]}")
    return 0


def run_remove(args: argparse.Namespace) -> int:
    from binpose.bins.catalogue import BinCatalogue

    b = BinCatalogue().remove(args.name)
    print(f"removed {b.name}")
    return 0
