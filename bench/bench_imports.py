"""Why each function-local first-party import is not at its module's top: the import cost.

binpose keeps its own imports at module top, except where moving one there would make the
module load a heavy library it does not load today (torch, open3d, OpenCV, scipy,
matplotlib, rerun, FastAPI, pydantic, onnxruntime, ...), or would add a module to what
``binpose --help`` loads: the CLI and its argument parsers must start quickly (every
command pays it), the service's schemas must stay quick to import, and
``tests/test_lazy.py`` pins the heavy libraries. This script measures it:

1. every module of ``binpose``, ``service``, ``data_tools`` and ``synthetic`` is imported in
   a fresh interpreter, and the heavy libraries then in ``sys.modules`` are its cost;
2. ``binpose --help`` runs in a fresh interpreter, and the first-party modules it loads
   are the CLI's start-up;
3. every ``import`` of those packages inside a function is listed with what hoisting it
   would add to its module's cost (the imported module's heavy libraries that its importer
   does not load; for an importer the CLI loads at start-up, an imported module it does
   not), or the other reason it stays (the importer's own package, which imports the
   importer: a cycle; a name the module or the function binds otherwise).

A local import with nothing to add and no other reason is *hoistable*: the count printed
last, 0 when the tree keeps its rule. Usage (about 80 s on the 2-core machine)::

    .venv/bin/python bench/bench_imports.py            # the table of docs/bench/structure.md
    .venv/bin/python bench/bench_imports.py --list     # every local import and its reason
"""

from __future__ import annotations

import argparse
import ast
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIRST_PARTY = ("binpose", "service", "data_tools", "synthetic")
HEAVY = (
    "torch", "torchvision", "open3d", "cv2", "scipy", "matplotlib", "rerun", "fastapi",
    "starlette", "pydantic", "uvicorn", "onnxruntime", "onnx", "httpx", "prometheus_client",
    "tqdm", "PIL", "OpenEXR", "trimesh", "pandas", "sklearn",
)  # fmt: skip
_STARTUP = """
import contextlib, io, json, sys
from binpose.cli import main
try:
    with contextlib.redirect_stdout(io.StringIO()):
        main(["--help"])
except SystemExit:
    pass
before = {{m for m in sys.modules if m.split(".")[0] in {first!r}}}
exec(sys.argv[1] if len(sys.argv) > 1 else "")  # an import statement to try on top
after = {{m for m in sys.modules if m.split(".")[0] in {first!r}}}
print(json.dumps([sorted(before), sorted(after - before)]))
"""
_PROBE = """
import importlib, json, sys
importlib.import_module(sys.argv[1])
print(json.dumps(sorted(h for h in {heavy!r} if h in sys.modules)))
"""


def module_name(path: Path) -> str:
    """``binpose/refine/icp.py`` -> ``binpose.refine.icp`` (a package's ``__init__`` its
    package)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def sources() -> list[Path]:
    """The first-party modules (``__main__`` files left out: they run, not import)."""
    return [
        p
        for pkg in FIRST_PARTY
        for p in sorted((ROOT / pkg).rglob("*.py"))
        if p.name != "__main__.py"
    ]


def import_cost(module: str) -> set[str]:
    """The heavy libraries a fresh interpreter holds after importing ``module``."""
    out = subprocess.run(
        [sys.executable, "-c", _PROBE.format(heavy=HEAVY), module],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return set(json.loads(out.strip().splitlines()[-1]))


def cli_startup(statement: str = "") -> tuple[set[str], set[str]]:
    """The first-party modules a fresh interpreter holds after ``binpose --help``, and
    those that running ``statement`` (an import) then adds."""
    out = subprocess.run(
        [sys.executable, "-c", _STARTUP.format(first=FIRST_PARTY), statement],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    before, added = json.loads(out.strip().splitlines()[-1])
    return set(before), set(added)


def _cost_of(module: str, costs: dict[str, set[str]]) -> set[str] | None:
    while module and module not in costs:  # ``from binpose.scans import x``: the package
        module = module.rpartition(".")[0]
    return costs.get(module)


def _top_names(tree: ast.Module) -> set[str]:
    """Names the module binds at its top other than by a plain runtime import."""
    names = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif not isinstance(node, ast.Import | ast.ImportFrom):
            for sub in ast.walk(node):
                if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store):
                    names.add(sub.id)
                elif isinstance(sub, ast.Import | ast.ImportFrom):  # TYPE_CHECKING, try
                    names.update(a.asname or a.name.split(".")[0] for a in sub.names)
    return names


def local_imports(costs: dict[str, set[str]], startup: set[str]) -> list[tuple[str, int, str, str]]:
    """``(file, line, imported module, reason it stays)`` of every function-local import
    of the first-party packages; the reason is ``""`` for a hoistable one."""
    found = []
    for path in sources():
        importer = module_name(path)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top = _top_names(tree)
        own = costs[importer]
        for func in ast.walk(tree):
            if not isinstance(func, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for st in ast.walk(func):
                if isinstance(st, ast.ImportFrom) and not st.level and st.module:
                    modules = [st.module]
                elif isinstance(st, ast.Import):
                    modules = [a.name for a in st.names]
                else:
                    continue
                for m in modules:
                    if m.split(".")[0] not in FIRST_PARTY:
                        continue
                    cost = _cost_of(m, costs)
                    names = {a.asname or a.name.split(".")[0] for a in st.names}
                    if importer.startswith(m + "."):
                        reason = "its own package (a cycle)"
                    elif cost is None:
                        reason = "not a module of the tree"
                    elif cost - own:
                        reason = "would load " + ", ".join(sorted(cost - own))
                    elif importer in startup and cli_startup(ast.unparse(st))[1]:
                        reason = "would add to binpose --help's start-up"
                    elif names & top:
                        reason = "a name the module binds otherwise"
                    elif st not in func.body:
                        reason = "inside a try/if/with (optional or conditional)"
                    else:
                        reason = ""
                    found.append((str(path.relative_to(ROOT)), st.lineno, m, reason))
    return found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--list", action="store_true", help="every local import and its reason")
    args = ap.parse_args(argv)
    costs = {module_name(p): import_cost(module_name(p)) for p in sources()}
    startup, _ = cli_startup()
    rows = local_imports(costs, startup)
    light = sum(1 for c in costs.values() if not c)
    print(f"{len(costs)} modules; {light} load none of the heavy libraries on import")
    print(f"binpose --help loads {len(startup)} of them\n")
    if args.list:
        for path, line, module, reason in rows:
            print(f"  {path}:{line}  {module}  {reason or 'HOISTABLE'}")
        print()
    kinds = Counter(r.split(" (")[0] if r.startswith("its own") else r for *_, r in rows)
    print("| why a local first-party import stays | imports |")
    print("|---|---:|")
    for reason, n in sorted(kinds.items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"| {reason or '**hoistable** (nothing to gain by keeping it local)'} | {n} |")
    print(f"| all | {len(rows)} |")
    hoistable = kinds.get("", 0)
    print(f"\nhoistable: {hoistable}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
