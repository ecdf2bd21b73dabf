"""Named bins, ``--bin auto`` and the fill level, on held-out roots (issue 24's targets).

    .venv/bin/python bench/bench_bins.py                    # the shipped model

Roots (simulated once under ``--data``, 258 x 193, each skipped when present; **never
train or tune on them**), in a temporary bin catalogue (``BINPOSE_BINS``) that holds one
bin added by its size, ``bench_crate`` (``bins add bench_crate --size 560 380 260 --wall 12
--draft 3 --lip 12``; a size no training root drew exactly):

- ``bins-<name>``: the ``bins-exact`` preset (the real pose prior, the whole bin in view,
  clutter, no size jitter) drawing exactly that catalogue bin (``data simulate --bin``),
  for each of the six built-in classes and ``bench_crate``;
- ``fill-levels``: the ``fill-levels`` preset (empty bins, a few items, and full bins
  filled to 15..120 % of their depth); each scene's ``fill_truth.json`` holds the truth (a
  top-down height map of its contents, :func:`data_tools.simulator.dataset.scene_fill_truth`).

Measured through the Predictor with ``--refine icp``, the scene's ``bin.stl`` never used:

1. each ``bins-<name>`` scan with its bin named (``--bin NAME``): the share < 2 deg after
   refinement and the share verified (target: >= 95 % both), verified precision;
2. ``--bin auto`` on the first ``--auto-limit`` scans of every ``bins-<name>`` root: the
   share whose kept bin is the right one (target >= 95 %), and its time per scan against
   one named bin's in the same run (the cost per extra catalogue bin);
3. ``fill-levels`` with the scene's class named: the share of scans whose ``level`` is
   within 0.1 of the truth (target >= 90 %; also for ``mean_level``), and the share
   whose ``empty`` and ``overfilled`` flags are right (target >= 98 %).

Writes ``--out`` (Markdown) and a JSON beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CRATE = {
    "name": "bench_crate",
    "size": (560.0, 380.0, 260.0),
    "wall": 12.0,
    "draft": 3.0,
    "lip": 12.0,
}
CLASSES = (
    "grey_box",
    "small_white_basket",
    "large_wooden_box",
    "golden_bin",
    "small_grey_basket",
    "carton",
)
BINS = (*CLASSES, CRATE["name"])
SEED = 9500


def simulate(out: Path, preset: str, bins: list[str], scenes: int, scans: int, seed: int) -> None:
    """Write one root (skipped when its ``.simulated`` marker exists)."""
    from binpose.bins.catalogue import BinCatalogue
    from data_tools.simulator import ScannerModel, simulate_dataset
    from data_tools.simulator.presets import PRESETS

    if (out / ".simulated").is_file():
        return
    settings = dict(PRESETS[preset])
    noise = settings.pop("noise_scale", 1.0)
    catalogue = BinCatalogue()
    specs = [catalogue.get(b).spec for b in bins]
    simulate_dataset(
        out,
        scenes=scenes,
        scans_per_scene=scans,
        width=258,
        height=193,
        seed=seed,
        scanner=ScannerModel().with_noise_scale(noise),
        bin_specs=specs,
        overwrite=True,
        progress=False,
        **settings,
    )
    (out / ".simulated").touch()


def entries(root: Path, limit: int | None = None) -> list[Path]:
    from binpose.evaluation.evaluate import select_entries

    return [e.txt_path for e in select_entries(root)][:limit]


def scene_bin(path: Path) -> str:
    """The catalogue bin a scene drew: its folder's name after ``simNNN_``."""
    return path.parent.name.split("_", 1)[1]


def named_rows(predictor, roots: dict[str, Path], models: dict) -> dict:
    from binpose.pose import Pose
    from binpose.refine.confidence import CORRECT_ROT_DEG, CORRECT_T_MM
    from binpose.scans import read_scan

    rows = {}
    for name, root in roots.items():
        recs, t0 = [], time.perf_counter()
        for path in entries(root):
            scan = read_scan(path)
            pose = predictor.predict(scan, refine="icp", bin_model=models[name])
            truth = Pose.from_transform(scan.T_cam_bin, "annotation", symmetry=predictor.symmetry)
            err = pose.errors_to(truth)
            recs.append(
                {
                    "path": str(path),
                    "rot": err.rotation_deg,
                    "t": err.translation_mm,
                    "verified": bool(pose.verified),
                    "correct": err.rotation_deg < CORRECT_ROT_DEG
                    and err.translation_mm < CORRECT_T_MM,
                    "reason": pose.unverified_reason,
                    "ms": pose.timing_ms["total"],
                }
            )
        ver = [r for r in recs if r["verified"]]
        rows[name] = {
            "scans": len(recs),
            "lt2": float(np.mean([r["rot"] < 2.0 for r in recs])),
            "verified": len(ver) / len(recs),
            "precision": (sum(r["correct"] for r in ver) / len(ver)) if ver else float("nan"),
            "wrong_verified": sum(not r["correct"] for r in ver),
            "ms_per_scan": float(np.mean([r["ms"] for r in recs])),
            "seconds": time.perf_counter() - t0,
            "per_scan": recs,
        }
        r = rows[name]
        print(
            f"--bin {name:20s} n={r['scans']:3d} <2deg {r['lt2']:.1%} verified {r['verified']:.1%} "
            f"precision {r['precision']:.1%} ({r['ms_per_scan']:.0f} ms/scan)",
            flush=True,
        )
    return rows


def auto_rows(predictor, roots: dict[str, Path], models: dict, limit: int) -> dict:
    from binpose.pose import Pose
    from binpose.scans import read_scan

    every = [models[b] for b in BINS]
    recs = []
    for name, root in roots.items():
        for path in entries(root, limit):
            scan = read_scan(path)
            t0 = time.perf_counter()
            one = predictor.predict(scan, refine="icp", bin_model=models[name])
            t_one = time.perf_counter() - t0
            t0 = time.perf_counter()
            pose = predictor.predict(scan, refine="icp", bin_model=every)
            t_auto = time.perf_counter() - t0
            truth = Pose.from_transform(scan.T_cam_bin, "annotation", symmetry=predictor.symmetry)
            recs.append(
                {
                    "path": str(path),
                    "truth": name,
                    "picked": pose.bin["name"],
                    "verified": bool(pose.verified),
                    "rot": pose.errors_to(truth).rotation_deg,
                    "named_verified": bool(one.verified),
                    "s_one": t_one,
                    "s_auto": t_auto,
                }
            )
    right = float(np.mean([r["picked"] == r["truth"] for r in recs]))
    s_one = float(np.mean([r["s_one"] for r in recs]))
    s_auto = float(np.mean([r["s_auto"] for r in recs]))
    out = {
        "scans": len(recs),
        "right_bin": right,
        "verified": float(np.mean([r["verified"] for r in recs])),
        "s_named": s_one,
        "s_auto": s_auto,
        "ratio": s_auto / s_one,
        "per_extra_bin": (s_auto / s_one - 1) / (len(every) - 1),
        "per_scan": recs,
    }
    print(
        f"--bin auto ({len(every)} bins) n={out['scans']} right bin {right:.1%}, verified "
        f"{out['verified']:.1%}; {s_auto:.2f} s vs {s_one:.2f} s named = {out['ratio']:.2f}x "
        f"(+{out['per_extra_bin']:.2f}x per extra bin)",
        flush=True,
    )
    return out


def fill_rows(predictor, root: Path, models: dict) -> dict:
    from binpose.scans import read_scan

    recs = []
    for path in entries(root):
        truth = json.loads((path.parent / "fill_truth.json").read_text())
        scan = read_scan(path)
        pose = predictor.predict(scan, refine="icp", bin_model=models[scene_bin(path)])
        f = pose.fill or {}
        level, mean = f.get("level"), f.get("mean_level")
        recs.append(
            {
                "path": str(path),
                "truth_level": truth["level"],
                "truth_mean": truth["mean_level"],
                "level": level,
                "mean_level": mean,
                "rot": pose.errors_to(scan.T_cam_bin).rotation_deg,
                "verified": bool(pose.verified),
                "empty_truth": truth["empty"],
                "empty": f.get("empty"),
                "over_truth": truth["overfilled"],
                "overfilled": f.get("overfilled"),
            }
        )

    def within(key: str, tkey: str) -> float:
        return float(np.mean([r[key] is not None and abs(r[key] - r[tkey]) <= 0.1 for r in recs]))

    out = {
        "scans": len(recs),
        "level_within_0.1": within("level", "truth_level"),
        "mean_within_0.1": within("mean_level", "truth_mean"),
        "empty_right": float(np.mean([r["empty"] == r["empty_truth"] for r in recs])),
        "overfilled_right": float(np.mean([r["overfilled"] == r["over_truth"] for r in recs])),
        "truly_empty": int(sum(r["empty_truth"] for r in recs)),
        "truly_overfilled": int(sum(r["over_truth"] for r in recs)),
        "per_scan": recs,
    }
    _add_verified_fill(out)
    print(
        f"fill n={out['scans']}: level within 0.1 {out['level_within_0.1']:.1%} (mean level "
        f"{out['mean_within_0.1']:.1%}), empty right {out['empty_right']:.1%} "
        f"({out['truly_empty']} empty), overfilled right {out['overfilled_right']:.1%} "
        f"({out['truly_overfilled']} overfilled)",
        flush=True,
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--checkpoint", default="pretrained")
    ap.add_argument("--data", type=Path, default=Path("data/bins"))
    ap.add_argument("--scenes", type=int, default=8, help="scenes per bins-<name> root")
    ap.add_argument("--scans", type=int, default=4, help="scans per scene of a bins-<name> root")
    ap.add_argument("--fill-scenes", type=int, default=40)
    ap.add_argument("--fill-scans", type=int, default=3)
    ap.add_argument("--auto-limit", type=int, default=6, help="--bin auto scans per root")
    ap.add_argument("--out", type=Path, default=Path("docs/bench/bins.md"))
    ap.add_argument(
        "--rewrite", action="store_true", help="only write --out again from its JSON (no run)"
    )
    args = ap.parse_args(argv)
    if args.rewrite:
        result = json.loads(args.out.with_suffix(".json").read_text())
        _add_verified_fill(result["fill"])
        write(args, None, result)
        return 0

    with tempfile.TemporaryDirectory() as catalogue_dir:
        os.environ["BINPOSE_BINS"] = catalogue_dir
        from binpose.bins.catalogue import BinCatalogue
        from binpose.predictor import Predictor
        from binpose.pretrained import resolve_checkpoint

        catalogue = BinCatalogue()
        catalogue.add_size(CRATE["name"], CRATE["size"], wall_mm=CRATE["wall"],
                           draft_deg=CRATE["draft"], lip_mm=CRATE["lip"])  # fmt: skip
        models = {b: catalogue.get(b).model() for b in BINS}
        roots = {}
        for k, name in enumerate(BINS):
            roots[name] = args.data / f"bins-{name}"
            simulate(roots[name], "bins-exact", [name], args.scenes, args.scans, SEED + k)
        fill_root = args.data / "fill-levels"
        simulate(
            fill_root, "fill-levels", list(CLASSES), args.fill_scenes, args.fill_scans, SEED + 50
        )

        predictor = Predictor.from_checkpoint(resolve_checkpoint(args.checkpoint))
        result = {
            "named": named_rows(predictor, roots, models),
            "auto": auto_rows(predictor, roots, models, args.auto_limit),
            "fill": fill_rows(predictor, fill_root, models),
        }
    write(args, predictor, result)
    return 0


def _add_verified_fill(fill: dict) -> None:
    """The fill figures over the verified poses only (from the per-scan records)."""
    ver = [r for r in fill["per_scan"] if r["verified"]]
    fill["verified"] = len(ver)
    fill["verified_level_within_0.1"] = float(
        np.mean([r["level"] is not None and abs(r["level"] - r["truth_level"]) <= 0.1 for r in ver])
    )
    fill["verified_empty_right"] = float(np.mean([r["empty"] == r["empty_truth"] for r in ver]))
    fill["verified_overfilled_right"] = float(
        np.mean([r["overfilled"] == r["over_truth"] for r in ver])
    )


def write(args: argparse.Namespace, predictor, result: dict) -> None:
    named, auto, fill = result["named"], result["auto"], result["fill"]
    fingerprint = (
        predictor.checkpoint.fingerprint if predictor is not None else result.get("fingerprint")
    )
    result["fingerprint"] = fingerprint
    lines = [
        "# Named bins, `--bin auto` and the fill level (`bench/bench_bins.py`)",
        "",
        "Command (from the repository root; roots simulated under `data/bins` once):",
        "",
        f"    .venv/bin/python bench/bench_bins.py --checkpoint {args.checkpoint}",
        "",
        f"Model: `{args.checkpoint}` (weights fingerprint `{fingerprint}`), "
        "`--refine icp`, its calibration; the scene's `bin.stl` is never used (the bin is named). "
        "The module docstring says what each root is; correct means < 5 deg and < 10 mm.",
        "",
        "## Each bin named (`--bin NAME`; target >= 95 % < 2 deg and verified)",
        "",
        "| bin | scans | < 2 deg refined | verified | verified precision | wrong verified "
        "| ms / scan |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in named.items():
        prec = "n/a" if np.isnan(r["precision"]) else f"{r['precision']:.1%}"
        lines.append(
            f"| {name} | {r['scans']} | {r['lt2']:.1%} | {r['verified']:.1%} | {prec} | "
            f"{r['wrong_verified']} | {r['ms_per_scan']:.0f} |"
        )
    lines += [
        "",
        f"## `--bin auto` ({len(BINS)} catalogue bins; target >= 95 % the right bin)",
        "",
        f"{auto['scans']} scans ({args.auto_limit} per root): the right bin kept on "
        f"{auto['right_bin']:.1%}, verified {auto['verified']:.1%}. Time per scan "
        f"{auto['s_auto']:.2f} s against {auto['s_named']:.2f} s with the bin named, in the "
        f"same run: {auto['ratio']:.2f}x, {auto['per_extra_bin']:.2f}x of a named scan's time "
        "per extra catalogue bin.",
        "",
        "## Fill level (`fill-levels`; targets: >= 90 % within 0.1, flags >= 98 % right)",
        "",
        f"{fill['scans']} scans: `level` (median of the floor region's tops) within 0.1 of the "
        f"truth on {fill['level_within_0.1']:.1%}; `mean_level` within 0.1 on "
        f"{fill['mean_within_0.1']:.1%}; `empty` right on {fill['empty_right']:.1%} "
        f"({fill['truly_empty']} truly empty); `overfilled` right on "
        f"{fill['overfilled_right']:.1%} ({fill['truly_overfilled']} truly overfilled).",
        "",
        f"Over the {fill['verified']} verified poses only (what a cell acts on): `level` within "
        f"0.1 on {fill['verified_level_within_0.1']:.1%}, `empty` right on "
        f"{fill['verified_empty_right']:.1%}, `overfilled` right on "
        f"{fill['verified_overfilled_right']:.1%}. The fill is measured under the final pose: "
        "where the refinement slid the bin up onto its contents (unverified), their tops read "
        "as the floor and the bin as empty.",
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
