"""The five bin heads over seeds, for docs/bench/recipe.md ("The five heads over seeds").

    .venv/bin/python bench/recipe_seeds.py

Seed 0 is parsed from that page's "The paper's five heads at one recipe budget" table (the
third session's run, bf16 on the AMX machine: no per-row JSON was kept then); the other
seeds are the rows ``bench/bench_recipe.py --record docs/bench/recipe-seeds`` wrote (each
records its precision and CPU). Prints a Markdown table: per head, each seed's held-out
mean error, their mean ± sample std, and each seed's median and mAA(10°).
"""

from __future__ import annotations

import json
import re
import statistics
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
HEADS = (18, 11, 15, 19, 20)  # the bin paper's five, in its table's order
ROW = re.compile(r"\| (\d+) \| [^|]+ \| [^|]+ \| ([\d.]+) \| ([\d.]+) \| [\d.]+/([\d.]+)/[\d.]+ \|")


def seed0_rows(page: str) -> dict[int, dict[str, float]]:
    """Head id -> {"mean", "median", "maa10"} of the page's single-seed heads table."""
    section = page[page.index("## The paper's five heads at one recipe budget") :]
    out: dict[int, dict[str, float]] = {}
    for line in section.splitlines():
        if line.startswith("Our order"):
            break
        m = ROW.match(line)
        if m:
            out[int(m[1])] = {"mean": float(m[2]), "median": float(m[3]), "maa10": float(m[4])}
    return out


def recorded_rows(folder: Path) -> dict[int, dict[int, dict[str, Any]]]:
    """Head id -> seed -> the recorded row's held-out figures and precision."""
    out: dict[int, dict[int, dict[str, Any]]] = {}
    for path in sorted(folder.glob("*.json")):
        r = json.loads(path.read_text())
        out.setdefault(int(r["head"]), {})[int(r["seed"])] = {
            **{k: float(r["test"][k]) for k in ("mean", "median", "maa10")},
            "precision": r.get("precision", "?"),
        }
    return out


def main() -> int:
    from binpose.rotations import get_config

    first = seed0_rows((ROOT / "docs/bench/recipe.md").read_text())
    recorded = recorded_rows(ROOT / "docs/bench/recipe-seeds")
    seeds = sorted({s for rows in recorded.values() for s in rows})
    print(
        "| Id | Representation | Loss | seed 0 (bf16) mean ° | "
        + " | ".join(f"seed {s} mean °" for s in seeds)
        + " | mean ± std ° (n) | median ° per seed | mAA(10°) per seed |"
    )
    print("|" + "---|" * (7 + len(seeds)))
    for head in HEADS:
        cfg, mine = get_config(head), recorded.get(head, {})
        runs = [first[head]] + [mine[s] for s in seeds if s in mine]
        means = [r["mean"] for r in runs]
        sd = f"{statistics.stdev(means):.2f}" if len(means) > 1 else "–"
        per_seed = [f"{mine[s]['mean']:.2f}" if s in mine else "–" for s in seeds]
        medians = ", ".join(f"{r['median']:.2f}" for r in runs)
        maa = ", ".join(f"{r['maa10']:.2f}" for r in runs)
        print(
            f"| {head} | {cfg.representation.label} | {cfg.loss_label} "
            f"| {first[head]['mean']:.2f} | {' | '.join(per_seed)} "
            f"| {statistics.mean(means):.2f} ± {sd} ({len(means)}) | {medians} | {maa} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
