"""Structure figures of the source tree at one or more git revisions.

For each revision (checked out with ``git archive`` into a temporary folder):

- **functions over 100 lines**: every ``def`` (docstring included) in the ``.py`` files
  outside ``tests/`` and hidden folders, by Python's ``ast``;
- **``Any`` uses**: the ``Any`` name tokens in the same files (imports included);
- **duplicate pairs**: the first line of the ``duplicates`` tool (places sharing six or more
  identical or same-shape lines, whole tree, tests included), when it is on PATH;
- **local first-party imports**: ``import`` statements of binpose's own packages
  (``binpose``, ``service``, ``data_tools``, ``synthetic``) inside functions of those
  packages; ``bench/bench_imports.py`` says why each one left is not at its module's top.

The first revision is the baseline; each row gives its ratio to it. Usage (the figures of
docs/bench/structure.md)::

    .venv/bin/python bench/bench_structure.py a9c62d8 467ab7c HEAD
"""

from __future__ import annotations

import argparse
import ast
import io
import re
import shutil
import subprocess
import tarfile
import tempfile
import tokenize
from pathlib import Path

LONG = 100


def _sources(root: Path) -> list[Path]:
    out = []
    for p in sorted(root.rglob("*.py")):
        rel = p.relative_to(root)
        if rel.parts[0] == "tests" or any(part.startswith(".") for part in rel.parts):
            continue
        out.append(p)
    return out


def long_functions(root: Path) -> list[tuple[int, str, str]]:
    """``(lines, file, name)`` of every function longer than LONG lines, longest first."""
    found = []
    for p in _sources(root):
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > LONG:
                    found.append((n, str(p.relative_to(root)), node.name))
    return sorted(found, reverse=True)


def any_uses(root: Path) -> int:
    """The number of ``Any`` name tokens in the sources."""
    count = 0
    for p in _sources(root):
        tokens = tokenize.generate_tokens(io.StringIO(p.read_text(encoding="utf-8")).readline)
        count += sum(1 for t in tokens if t.type == tokenize.NAME and t.string == "Any")
    return count


FIRST_PARTY = ("binpose", "service", "data_tools", "synthetic")


def local_imports(root: Path) -> int:
    """Function-local imports of the first-party packages inside those packages."""
    count = 0
    for pkg in FIRST_PARTY:
        for p in sorted((root / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
                if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    continue
                for sub in ast.walk(node):
                    if isinstance(sub, ast.ImportFrom) and not sub.level and sub.module:
                        count += sub.module.split(".")[0] in FIRST_PARTY
                    elif isinstance(sub, ast.Import):
                        count += any(a.name.split(".")[0] in FIRST_PARTY for a in sub.names)
    return count


def duplicate_pairs(root: Path) -> int | None:
    """The pair count of ``duplicates --most 1`` (None when the tool is not installed)."""
    tool = shutil.which("duplicates")
    if tool is None:
        return None
    out = subprocess.run(
        [tool, "--most", "1", "--seconds", "120"],
        cwd=root,
        capture_output=True,
        text=True,
        check=False,
    ).stdout
    m = re.match(r"\s*(\d+) pairs", out) or re.match(r"\s*no duplicates", out)
    return None if m is None else int(m.group(1)) if m.groups() else 0


def checkout(repo: Path, rev: str, dest: Path) -> Path:
    """The tree of ``rev`` (tracked files only) extracted under ``dest``."""
    data = subprocess.run(
        ["git", "-C", str(repo), "archive", "--format=tar", rev],
        capture_output=True,
        check=True,
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")
    subprocess.run(["git", "init", "-q", str(dest)], check=True)  # duplicates reads git trees
    subprocess.run(["git", "-C", str(dest), "add", "-A"], check=True)
    return dest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("revs", nargs="+", help="git revisions; the first is the baseline")
    ap.add_argument("--repo", type=Path, default=Path(__file__).resolve().parents[1])
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, rev in enumerate(args.revs):
            root = checkout(args.repo, rev, Path(tmp) / f"r{k}")
            sha = subprocess.run(
                ["git", "-C", str(args.repo), "rev-parse", "--short", rev],
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
            figures = (long_functions(root), any_uses(root), duplicate_pairs(root))
            rows.append((rev, sha, *figures, local_imports(root)))
    base = rows[0]

    def ratio(a: float | None, b: float | None) -> str:
        return "n/a" if a is None or not b else f"{a / b:.2f}"

    print("| revision | functions > 100 lines | `Any` uses | duplicate pairs | local imports |")
    print("|---|---:|---:|---:|---:|")
    for rev, sha, long, anys, dups, local in rows:
        print(
            f"| {rev} ({sha}) | {len(long)} ({ratio(len(long), len(base[2]))}x) "
            f"| {anys} ({ratio(anys, base[3])}x) "
            f"| {'n/a' if dups is None else dups} ({ratio(dups, base[4])}x) "
            f"| {local} ({ratio(local, base[5])}x) |"
        )
    rev, sha, long, *_ = rows[-1]
    print(f"\nfunctions over {LONG} lines at {rev} ({sha}):")
    for n, path, name in long:
        print(f"  {n:4d}  {path}  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
