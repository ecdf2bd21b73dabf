"""``binpose data check`` and ``binpose data index``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from binpose.cli import _outputs as shared
from binpose.scans.check import check_roots
from binpose.scans.index import write_index
from binpose.scans.splits import make_splits

CHECK_DESCRIPTION = """\
Check dataset roots in the bin dataset's format before training: scans per scene, skipped
files (failed annotations such as scan_003_bad.txt, method outputs such as
prediction_scan_003.txt) with the reason, left-handed annotations that get the det fix,
real vs synthetic counts, split sizes (all data and --real-only), and every problem with
its file and line: missing/unreadable/truncated positions EXR, wrong channel count,
annotations with the wrong count of numbers or non-finite values, non-orthonormal
rotations (tolerance 1e-3), corners that disagree with the transform (5 mm; against
bin.stl when the scene has one), all-invalid scans.

Exit status: 0 when the data is usable, 1 when problems were found, 2 on usage errors
(e.g. a missing root)."""

INDEX_DESCRIPTION = """\
Write the dataset index JSON: a flat list of entries with the reference code's fields
(dir, exr_positions_path, txt_path, corners, orig_transform, proper_transform) plus
intensity_path, synthetic and split. Paths are relative to the index file's folder.
Split: entry i of a training root (sorted order) is validation when i % 5 == 0; test roots
are used whole; --real-only drops synthetic scenes after the split is assigned."""


def _add_roots(p: argparse.ArgumentParser) -> None:
    """The dataset-root arguments ``check`` and ``index`` share."""
    p.add_argument("roots", nargs="+", type=Path, metavar="ROOT", help="training root(s)")
    p.add_argument(
        "--test-root",
        action="append",
        type=Path,
        default=[],
        metavar="ROOT",
        help="a root used whole as the test split (repeatable; default: none)",
    )


CHECK_HELP = "check dataset roots and report every problem (exit 1 when any)"
INDEX_HELP = "write the dataset index JSON (paths, transforms, splits)"


def register(sub: argparse._SubParsersAction) -> None:
    p = shared.add_command(sub, "check", help=CHECK_HELP, description=CHECK_DESCRIPTION)
    _add_roots(p)
    p.add_argument(
        "--real-only",
        action="store_true",
        help="report split sizes without synthetic scenes (default: all data)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=run_check)

    q = shared.add_command(sub, "index", help=INDEX_HELP, description=INDEX_DESCRIPTION)
    _add_roots(q)
    q.add_argument(
        "--real-only", action="store_true", help="leave out synthetic scenes (default: keep)"
    )
    q.add_argument("--out", type=Path, required=True, help="the index JSON to write")
    q.set_defaults(func=run_index)


def _table(rows: list[list[str]], right: set[int]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    out = []
    for k, row in enumerate(rows):
        cells = [
            c.rjust(widths[i]) if i in right else c.ljust(widths[i]) for i, c in enumerate(row)
        ]
        out.append("  ".join(cells).rstrip())
        if k == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)


def format_report(report) -> str:
    """The human-readable form of a :class:`binpose.scans.CheckReport`."""
    lines = []
    rows = [["scene", "kind", "scans", "skipped", "det-fixed", "problems"]]
    for s in report.scenes:
        rows.append(
            [
                f"{s.root.name}/{s.scene}",
                "synthetic" if s.synthetic else "real",
                str(s.scans),
                str(s.skipped),
                str(s.det_fixed),
                str(s.problems),
            ]
        )
    rows.append(
        [
            "total",
            "",
            str(report.scans),
            str(len(report.skipped)),
            str(len(report.det_fixed)),
            str(len(report.problems)),
        ]
    )
    lines.append(_table(rows, right={2, 3, 4, 5}))
    lines.append("")
    lines.append(f"scans: {report.scans} (real {report.real}, synthetic {report.synthetic})")
    lines.append(f"det-fixed (left-handed) annotations: {len(report.det_fixed)}")
    for name, sizes in (("all data", report.splits_all), ("real only", report.splits_real_only)):
        mark = "  <- used" if (name == "real only") == report.real_only else ""
        lines.append(
            f"splits ({name}): train {sizes['train']}, val {sizes['val']}, "
            f"test {sizes['test']}{mark}"
        )
    if report.skipped:
        lines.append("")
        lines.append(f"skipped files ({len(report.skipped)}):")
        lines.extend(f"  {s.path}: {s.reason}" for s in report.skipped)
    lines.append("")
    if report.problems:
        lines.append(f"problems ({len(report.problems)}):")
        lines.extend(f"  {p}" for p in report.problems)
        lines.append("")
        lines.append(f"NOT USABLE: {len(report.problems)} problem(s) found")
    else:
        lines.append("OK: no problems found")
    return "\n".join(lines)


def run_check(args: argparse.Namespace) -> int:
    report = check_roots(args.roots, args.test_root, real_only=args.real_only, progress=None)
    if args.json:
        print(json.dumps(report.to_dict(), indent=1))
    else:
        print(format_report(report))
    return 0 if report.usable else 1


def run_index(args: argparse.Namespace) -> int:
    splits = make_splits(args.roots, args.test_root, real_only=args.real_only)
    n = sum(splits.sizes().values())
    if n == 0:
        from binpose.errors import DataRootError

        raise DataRootError("no annotated scans found in the given roots; nothing to index")
    write_index(args.out, splits)
    s = splits.sizes()
    print(
        f"wrote {n} entries (train {s['train']}, val {s['val']}, test {s['test']}"
        f"{', real only' if args.real_only else ''}) to {args.out}",
        file=sys.stdout,
    )
    return 0
