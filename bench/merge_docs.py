"""Assemble docs/benchmarks.md from the per-topic pages under docs/bench/.

    .venv/bin/python bench/merge_docs.py

Each page holds its own command and figures; this file only concatenates them in a fixed
order under one index, so that docs/benchmarks.md is never edited by hand.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

ORDER = [
    "rotations",
    "reader",
    "data",
    "simulator",
    "pose_prior",
    "training",
    "recipe",
    "inference",
    "accuracy",
    "verify",
    "conditions",
    "retrain",
    "bins",
    "service",
    "soak",
    "viz",
    "renderer",
    "cube-bn",
    "install",
    "structure",
]
HEADER = """# Benchmarks

Every figure below was measured with the command shown beside it, on the project's 2-core
x86-64 CPU machine (no GPU). During development that machine was shared with other jobs,
so absolute wall-clock figures are noisy; each page says the load it ran under and gives
ratios against a baseline measured in the same run, which are the figures to compare.
Regenerate this page with `.venv/bin/python bench/merge_docs.py` after rerunning a bench.

"""


LINK = re.compile(r"(\]\()([^)\s]+)\)")


def rebase_links(text: str) -> str:
    """A page's relative links and images, written from docs/bench/, made to point from
    docs/ (``training.md`` -> ``bench/training.md``, ``../README.md`` -> ``README.md``)."""

    def rebase(m: re.Match[str]) -> str:
        target = m[2]
        if target.startswith(("#", "/")) or "://" in target or target.startswith("mailto:"):
            return m[0]
        return f"{m[1]}{posixpath.normpath(posixpath.join('bench', target))})"

    return LINK.sub(rebase, text)


def main() -> None:
    root = Path(__file__).resolve().parents[1]
    pages = root / "docs" / "bench"
    names = [n for n in ORDER if (pages / f"{n}.md").exists()]
    names += sorted(p.stem for p in pages.glob("*.md") if p.stem not in ORDER)
    parts = [HEADER, "Contents: " + ", ".join(f"[{n}](#{n})" for n in names) + "\n"]
    for name in names:
        text = rebase_links((pages / f"{name}.md").read_text(encoding="utf-8").strip())
        lines = text.splitlines()
        if lines and lines[0].startswith("# "):
            lines[0] = "#" + lines[0]  # demote each page's title to a section
        parts.append(f'\n<a id="{name}"></a>\n\n' + "\n".join(lines) + "\n")
    (root / "docs" / "benchmarks.md").write_text("".join(parts), encoding="utf-8")
    print(f"docs/benchmarks.md: {len(names)} sections")


if __name__ == "__main__":
    main()
