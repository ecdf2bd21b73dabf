"""Training-recipe benchmark: what makes the bin network learn on 2 CPU cores.

One factor at a time against a base recipe, each row trained with ``binpose train``'s
library call and scored on a **held-out** simulated root (another seed, a bin class absent
from training, a noisier scanner, another distance range; see docs/bench/recipe.md):

- dataset size: 500 / 2,000 / 10,000 scans at the same number of training samples;
- input size: 128x96 vs 256x192 (at about the same CPU time);
- input channels: xyz, xyzi, xyzin (+ surface normals from the organised cloud);
- symmetry handling: canonical labels (the bin paper), the loss minimised over the
  symmetry group, and the continuous pose-class head 24 (binsym9d: z and x x^T);
- the learning-rate schedule: cosine with warm-up vs constant (the paper);
- domain randomisation: the scanner's noise drawn per scene (x0.5..x2) in training.

Every row is resumable (a finished row's ``row.json`` is kept; an interrupted one continues
from its ``last.pt``). Usage (the figures of docs/bench/recipe.md)::

    .venv/bin/python bench/bench_recipe.py --train data/recipe/train \\
        --train-dr data/recipe/train_dr --test data/recipe/test --out bench_out/recipe \\
        --samples 32000

Prints the table (Markdown) and writes OUT/recipe.md and OUT/recipe.json.

The paper's five heads at the recipe's settings and one budget, beside the paper's
real-only and all-data tables (``--heads``; ``--set`` overrides the base recipe)::

    .venv/bin/python bench/bench_recipe.py --train data/recipe/train \
        --test data/recipe/test --out bench_out/heads --samples 32000 \
        --set channels=xyzin --heads 11 15 18 19 20

writes OUT/heads.md beside OUT/recipe.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from binpose.jsontypes import JsonDict

BASE: JsonDict = {
    "root": "train",
    "scans": 2000,
    "width": 128,
    "height": 96,
    "channels": "xyzi",
    "head": "18",
    "symmetry_loss": "canonical",
    "schedule": "cosine",
    "budget": 1.0,
}

ROWS: dict[str, JsonDict] = {
    "base": {},
    "data-500": {"scans": 500},
    "data-10k": {"scans": 10000},
    "input-256x192": {"width": 256, "height": 192, "budget": 0.3},
    "channels-xyz": {"channels": "xyz"},
    "channels-xyzin": {"channels": "xyzin"},
    "symmetry-min-loss": {"symmetry_loss": "min"},
    "symmetry-binsym9d": {"head": "24"},
    "schedule-constant": {"schedule": "constant"},
    "dr-noise": {"root": "train_dr"},
    "recipe-binsym9d-xyzin": {"head": "24", "channels": "xyzin"},
}
"""Each row changes the base recipe in the named factor only. ``budget`` scales the number
of training samples (256x192 costs about 3.3x the CPU time per sample of 128x96, so 0.3
keeps the CPU time about equal). ``root`` picks the training root: ``train`` (--train) or
``train_dr`` (--train-dr: the same generator with the scanner's noise randomised per scene)."""


def subset_root(train: Path, scans: int, out: Path) -> tuple[Path, int]:
    """A root of symlinks to the first scene folders of ``train`` holding about ``scans``."""
    scenes = sorted(p for p in train.iterdir() if p.is_dir())
    per = [sum(1 for _ in p.glob("scan_*_positions.exr")) for p in scenes]
    chosen, total = [], 0
    for p, n in zip(scenes, per, strict=True):
        if total >= scans:
            break
        chosen.append(p)
        total += n
    root = out / "roots" / f"scans{scans}"
    root.mkdir(parents=True, exist_ok=True)
    for p in chosen:
        link = root / p.name
        if not link.exists():
            link.symlink_to(p.resolve(), target_is_directory=True)
    return root, total


def run_row(name: str, cfg: JsonDict, args: argparse.Namespace, seed: int) -> JsonDict:
    """Train one row with ``seed`` and score its best.pt on the held-out root (network alone)."""
    from binpose.evaluation import evaluate_checkpoints, select_entries
    from binpose.scans.splits import make_splits
    from binpose.training.runs import TrainOptions, resolve_heads, train_runs

    row_dir = args.out / name
    done = row_dir / "row.json"
    recorded = args.record / f"{name}.json" if args.record else None
    for path in (recorded, done):
        if path is not None and path.exists():
            return json.loads(path.read_text())
    source = getattr(args, cfg["root"])
    if source is None:
        raise SystemExit(f"row {name} needs --{cfg['root'].replace('_', '-')} ROOT")
    links = args.out if cfg["root"] == "train" else args.out / cfg["root"]
    root, n_scans = subset_root(source, cfg["scans"], links)
    n_train = len(make_splits([root]).train)
    samples = int(args.samples * cfg["budget"])
    epochs = max(1, math.ceil(samples / n_train))
    opts = TrainOptions(
        train_roots=[str(root)],
        out=str(row_dir),
        heads=[cfg["head"]],
        epochs=epochs,
        width=cfg["width"],
        height=cfg["height"],
        channels=cfg["channels"],
        schedule=cfg["schedule"],
        warmup_epochs=0.05 * epochs,
        symmetry_loss=cfg["symmetry_loss"],
        seed=seed,
        resume=True,
        progress=sys.stderr.isatty(),
    )
    print(
        f"== {name}: {n_scans} scans ({n_train} training), {epochs} epochs, seed {seed}",
        flush=True,
    )
    rows = train_runs(opts, log=lambda m: print(f"   {m}", flush=True))
    best = Path(rows[0]["best_path"])
    entries = select_entries(args.test, "test")
    ev = evaluate_checkpoints([best], entries, refine="none", progress=False, skip_bad=True)[0]
    test = ev.summary()
    cfg_obj = resolve_heads([cfg["head"]])[0]
    result = {
        "row": name,
        **cfg,
        "seed": seed,
        "head_name": cfg_obj.name,
        "n_scans": n_scans,
        "n_train": n_train,
        "epochs": epochs,
        "samples": epochs * n_train,
        "best_epoch": rows[0]["best_epoch"],
        "val": rows[0]["best_val"],
        "test": test,
        "n_test": len(ev.results),
        "checkpoint": str(best),
        "precision": rows[0]["precision"],
        "cpu": cpu_description(),
    }
    result["train_minutes"] = round(train_minutes(result), 2)
    from binpose.io_utils import atomic_write_text

    text = json.dumps(result, indent=2, default=float) + "\n"
    atomic_write_text(done, text)
    if recorded is not None:
        recorded.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(recorded, text)
    return result


def cpu_description() -> str:
    """The CPU's model name and torch's vector capability (a row's speed and its precision
    ``auto`` depend on them: bf16 on AVX512-BF16/AMX, fp32 elsewhere)."""
    import platform

    import torch

    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} CPUs, torch {torch.backends.cpu.get_cpu_capability()}"


def train_minutes(result: JsonDict) -> float:
    """Wall minutes of the row's training epochs (train + validation), summed over every
    process that ran it (an interrupted row resumes: its CPU time above would miss the
    first part), from the run's metrics.csv."""
    from binpose.training.metrics_log import read_metrics_csv

    if "train_minutes" in result:  # recorded with the row (--record: the run may be gone)
        return float(result["train_minutes"])
    path = Path(result["checkpoint"]).parent / "metrics.csv"
    if not path.is_file():
        return float("nan")
    return sum(float(r["seconds"]) for r in read_metrics_csv(path)) / 60.0


def table(results: list[JsonDict]) -> str:
    head = (
        "| row | scans (train) | input | channels | symmetry | head | schedule | epochs "
        "| test mean ° | test median ° | test mAA(5/10/20) | test t mean mm | val mean ° "
        "| train min (2 cores) |"
    )
    lines = [head, "|" + "---|" * 14]
    for r in results:
        t = r["test"]
        sym = "pose class (24)" if r["head"] == "24" else r["symmetry_loss"]
        lines.append(
            f"| {r['row']} | {r['n_scans']} ({r['n_train']}) | {r['width']}x{r['height']} "
            f"| {r['channels']} | {sym} | {r['head_name']} | {r['schedule']} | {r['epochs']} "
            f"| {t['mean']:.2f} | {t['median']:.2f} "
            f"| {t['maa5']:.2f}/{t['maa10']:.2f}/{t['maa20']:.2f} | {t['t_mean_mm']:.1f} "
            f"| {r['val']['mean']:.2f} | {train_minutes(r):.1f} |"
        )
    return "\n".join(lines)


def heads_table(results: list[JsonDict]) -> str:
    """Our held-out figures beside the paper's (real scans, its Tables real-only/all data)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_accuracy import PAPER

    lines = [
        "| Id | Representation | Loss | ours: mean ° | median ° | mAA 5/10/20 "
        "| paper real only: mean ° | median ° | mAA 5/10/20 "
        "| paper all data: mean ° | median ° | mAA 5/10/20 |",
        "|" + "---|" * 12,
    ]
    from binpose.rotations import get_config

    for r in results:
        cfg = get_config(r["head"])
        t = r["test"]
        cells = [
            str(cfg.id),
            cfg.representation.label,
            cfg.loss_label,
            f"{t['mean']:.2f}",
            f"{t['median']:.2f}",
            f"{t['maa5']:.2f}/{t['maa10']:.2f}/{t['maa20']:.2f}",
        ]
        for key in ("real only", "all data"):
            m, med, a5, a10, a20 = PAPER[key][cfg.id]
            cells += [f"{m:.2f}", f"{med:.2f}", f"{a5:.2f}/{a10:.2f}/{a20:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def seam_split(test: Path, results: list[JsonDict], band: float = 0.2) -> str:
    """Test errors near the canonical labels' seam (|R[0, 1]| < band) and elsewhere, per row.

    The bin paper's rule flips the label's first two columns where ``R[0, 1]`` changes sign:
    a network regressing canonical labels must jump there.
    """
    import numpy as np

    from binpose.data.labels import make_label
    from binpose.evaluation import evaluate_checkpoints, select_entries
    from binpose.scans import read_scan

    entries = select_entries(test, "test")
    r01 = np.array([make_label(read_scan(e.txt_path))[0][0, 1] for e in entries])
    near = np.abs(r01) < band
    lines = [
        f"| row | near the seam (abs R[0,1] < {band}): n, mean °, median ° | elsewhere: n, mean °, "
        "median ° |",
        "|---|---|---|",
    ]
    for r in results:
        ev = evaluate_checkpoints([r["checkpoint"]], entries, progress=False, skip_bad=True)[0]
        paths = {str(res.path) for res in ev.results}
        keep = np.array([str(e.txt_path) in paths for e in entries])
        err, m = ev.rot_errors(), near[keep]
        lines.append(
            f"| {r['row']} | {m.sum()}, {err[m].mean():.2f}, {np.median(err[m]):.2f} "
            f"| {(~m).sum()}, {err[~m].mean():.2f}, {np.median(err[~m]):.2f} |"
        )
    return "\n".join(lines)


def row_name(name: str, seed: int) -> str:
    """A row's folder: ``name`` for seed 0 (the single-seed runs' folders), else
    ``name-seedN``."""
    return name if seed == 0 else f"{name}-seed{seed}"


def seeds_table(results: list[JsonDict]) -> str:
    """Per configuration, the held-out figures over its seeds: mean ± sample std (n - 1)."""
    import numpy as np

    from binpose.rotations import get_config

    groups: dict[str, list[JsonDict]] = {}
    for r in results:
        groups.setdefault(r["row"].split("-seed")[0], []).append(r)
    lines = [
        "| row | Id | Representation | Loss | seeds | test mean ° | test median ° "
        "| mAA(5°) | mAA(10°) | mAA(20°) | t mean mm | per seed: mean ° | precision |",
        "|" + "---|" * 13,
    ]
    for name, rows in groups.items():
        cfg = get_config(rows[0]["head"])

        def ms(key: str, rows: list[JsonDict] = rows, digits: int = 2) -> str:
            v = np.array([float(r["test"][key]) for r in rows])
            sd = float(np.std(v, ddof=1)) if len(v) > 1 else float("nan")
            return f"{v.mean():.{digits}f} ± {sd:.{digits}f}"

        per = ", ".join(f"{r['test']['mean']:.2f}" for r in sorted(rows, key=lambda r: r["seed"]))
        seeds = ",".join(str(r["seed"]) for r in sorted(rows, key=lambda r: r["seed"]))
        # rows recorded before the precision was: unknown
        precisions = ",".join(sorted({str(r.get("precision", "?")) for r in rows}))
        lines.append(
            f"| {name} | {cfg.id} | {cfg.representation.label} | {cfg.loss_label} | {seeds} "
            f"| {ms('mean')} | {ms('median')} | {ms('maa5')} | {ms('maa10')} | {ms('maa20')} "
            f"| {ms('t_mean_mm', digits=1)} | {per} | {precisions} |"
        )
    return "\n".join(lines)


def _parse_set(items: list[str]) -> JsonDict:
    out: JsonDict = {}
    for item in items:
        key, _, value = item.partition("=")
        if key not in BASE or not value:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE with KEY one of {list(BASE)}")
        out[key] = type(BASE[key])(value)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--train", type=Path, required=True, help="the simulated training root")
    ap.add_argument("--test", type=Path, required=True, help="the held-out simulated root")
    ap.add_argument(
        "--train-dr", type=Path, default=None, help="a root simulated with --noise-scale-range"
    )
    ap.add_argument("--out", type=Path, default=Path("bench_out/recipe"))
    ap.add_argument(
        "--samples", type=int, default=32000, help="training samples per row (x its budget)"
    )
    ap.add_argument("--seed", type=int, default=0, help="the seed of every row")
    ap.add_argument(
        "--seeds",
        nargs="+",
        type=int,
        default=None,
        help="train every row once per seed (folders NAME, NAME-seed1, ...) and write "
        "OUT/seeds.md: mean ± std over the seeds",
    )
    ap.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write each finished row's result to DIR/ROW.json, and skip a row found "
        "there: a folder to commit, so that a multi-seed run continues in a fresh checkout",
    )
    ap.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", help="base overrides")
    ap.add_argument("--heads", nargs="+", default=None, help="train these heads instead of ROWS")
    ap.add_argument(
        "--seam",
        nargs="+",
        default=None,
        metavar="ROW",
        help="after training, split these rows' test errors at the canonical labels' seam",
    )
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    args.out.mkdir(parents=True, exist_ok=True)
    from binpose.io_utils import atomic_write_text

    base = {**BASE, **_parse_set(args.set)}
    plan = (
        [(f"head-{h}", {**base, "head": str(h)}) for h in args.heads]
        if args.heads
        else [(name, {**base, **ROWS[name]}) for name in args.rows]
    )
    seeds = args.seeds or [args.seed]
    results = []
    for seed in seeds:  # seed-major: every row has seed 0 before any has seed 1
        for name, cfg in plan:
            results.append(run_row(row_name(name, seed), cfg, args, seed))
            atomic_write_text(args.out / "recipe.md", table(results) + "\n")
            atomic_write_text(args.out / "recipe.json", json.dumps(results, indent=2) + "\n")
            if args.heads:
                atomic_write_text(args.out / "heads.md", heads_table(results) + "\n")
            if len(seeds) > 1:
                atomic_write_text(args.out / "seeds.md", seeds_table(results) + "\n")
    print(table(results))
    if len(seeds) > 1:
        print(seeds_table(results))
    if args.heads:
        print(heads_table(results))
    if args.seam:
        seam = seam_split(args.test, [r for r in results if r["row"] in args.seam])
        atomic_write_text(args.out / "seam.md", seam + "\n")
        print(seam)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
