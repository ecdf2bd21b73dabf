"""``binpose data``: dataset tools (check, index, simulate)."""

from __future__ import annotations

import argparse

from binpose._lazy import import_present

DATA_MODULES = (
    "binpose.cli.data_check",  # check, index
    "binpose.cli.data_simulate",  # simulate
)


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "data",
        help="check, index or simulate datasets in the bin dataset's format",
        description="Dataset tools for roots in the bin dataset's format.",
    )
    data_sub = parser.add_subparsers(dest="data_command", metavar="DATA_COMMAND")
    for module in import_present(DATA_MODULES):
        module.register(data_sub)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
