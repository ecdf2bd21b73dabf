"""One row per held-out condition: the network, the refinement, the verification.

    .venv/bin/python bench/bench_conditions.py                    # the shipped model
    .venv/bin/python bench/bench_conditions.py --checkpoint runs/real/binsym9d-l2/best.pt

Roots (simulated once under ``--data``, 258 x 193, each skipped when present; **never
train or tune on them**):

- ``real-test-poses``: one scene per real PhoXi scene of ``test_*.json``, a scan at each
  annotated pose (:func:`data_tools.simulator.replay.simulate_at_real_poses`);
- ``held-out``: the first model's own held-out root (``--preset held-out``, legacy poses);
- ``cond-*``: one condition each (``data_tools/simulator/presets.py``): partial view, near
  (600..900 mm), far (1750..2000 mm), steep (40..60 deg), full bins, tapered walls,
  flanges, dark bins, other scanners (focal length 0.6..1.7 x), sizes never trained on
  (lengths 780..900 mm). All but ``cond-partial`` keep the whole bin in view.

Per root, through the Predictor with ``--refine icp`` (one call per scan): the network's
rotation error (mean, median) and its translation error (median), the share of final poses
< 2 deg, the share verified, the share ambiguous, the verified precision (correct: < 5 deg
and < 10 mm), the number of wrong poses verified and the mean time per scan (the whole
``predict``, ms). Writes ``--out`` (Markdown) and a JSON beside it (every scan, with the
candidate chosen); prints each row as it finishes. ``--no-box-search`` refines without the
box hypotheses from the scan (:mod:`binpose.refine.detect`), for a comparison.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOTS = (
    "real-test-poses",
    "held-out",
    "cond-partial",
    "cond-near",
    "cond-far",
    "cond-steep",
    "cond-full",
    "cond-tapered",
    "cond-flanged",
    "cond-dark",
    "cond-scanner",
    "cond-sizes",
)
SEEDS = {name: 9300 + k for k, name in enumerate(ROOTS)}
SEEDS["held-out"] = 9001  # the first model's own held-out root (data/recipe/test)


def simulate(name: str, out: Path, scenes: int, scans: int) -> None:
    """Write the root of one condition (skipped when its ``.simulated`` marker exists)."""
    from data_tools.simulator import ScannerModel, simulate_dataset
    from data_tools.simulator.presets import PRESETS
    from data_tools.simulator.replay import simulate_at_real_poses

    if (out / ".simulated").is_file():
        return
    if out.is_dir() and any(out.iterdir()):
        # a root of someone else's (a validation root of other seeds): never overwrite it
        # with this condition's held-out seeds
        raise SystemExit(
            f"error: {out} holds scans but no .simulated marker; simulated by hand? "
            f"touch {out / '.simulated'} to use it as it is, or remove it"
        )
    if name == "real-test-poses":
        simulate_at_real_poses(out, split="test", seed=SEEDS[name], overwrite=True, progress=False)
    else:
        settings = dict(PRESETS[name])
        noise = settings.pop("noise_scale", 1.0)
        n_scenes, n_scans = (30, 10) if name == "held-out" else (scenes, scans)
        simulate_dataset(
            out,
            scenes=n_scenes,
            scans_per_scene=n_scans,
            width=258,
            height=193,
            seed=SEEDS[name],
            scanner=ScannerModel().with_noise_scale(noise),
            overwrite=True,
            progress=False,
            **settings,
        )
    (out / ".simulated").touch()


def evaluate(predictor, root: Path, limit: int | None, positions_only: bool = False) -> dict:
    """The row of one root, and its per-scan records (``positions_only``: every scan's
    intensity map dropped first, as a depth camera's scan has none)."""
    from binpose.errors import ScanFormatError
    from binpose.evaluation.evaluate import select_entries
    from binpose.pose import Pose
    from binpose.refine.confidence import CORRECT_ROT_DEG, CORRECT_T_MM
    from binpose.scans import read_scan

    scans = []
    t0 = time.perf_counter()
    for e in select_entries(root)[:limit]:
        try:
            scan = read_scan(e.txt_path)
            if positions_only:
                scan = dataclasses.replace(scan, intensity=None, intensity_path=None)
            t_scan = time.perf_counter()
            pose = predictor.predict(scan, refine="icp")
            ms = (time.perf_counter() - t_scan) * 1e3
        except ScanFormatError as exc:  # too few points: counted as a failure, unverified
            scans.append({"path": str(e.txt_path), "failed": exc.message})
            continue
        truth = Pose.from_transform(scan.T_cam_bin, "annotation", symmetry=predictor.symmetry)
        net, fin = pose.network_pose.errors_to(truth), pose.errors_to(truth)
        scans.append(
            {
                "path": str(e.txt_path),
                "net_rot": net.rotation_deg,
                "net_t": net.translation_mm,
                "rot": fin.rotation_deg,
                "t": fin.translation_mm,
                "verified": bool(pose.verified),
                "ambiguous": bool(pose.ambiguous),
                "free": pose.free_directions,
                "confidence": None if pose.confidence is None else float(pose.confidence),
                "correct": fin.rotation_deg < CORRECT_ROT_DEG and fin.translation_mm < CORRECT_T_MM,
                "reason": pose.unverified_reason,
                "chosen": None if pose.refinement is None else pose.refinement.chosen.source,
                "ms": ms,
            }
        )
    ok = [s for s in scans if "failed" not in s]
    n = len(scans)
    ver = [s for s in ok if s["verified"]]
    wrong = [s for s in ver if not s["correct"]]
    return {
        "scans": n,
        "failed": n - len(ok),
        "net_mean": float(np.mean([s["net_rot"] for s in ok])) if ok else float("nan"),
        "net_median": float(np.median([s["net_rot"] for s in ok])) if ok else float("nan"),
        "net_t_median": float(np.median([s["net_t"] for s in ok])) if ok else float("nan"),
        "lt2": sum(s["rot"] < 2.0 for s in ok) / max(n, 1),
        "verified": len(ver) / max(n, 1),
        "ambiguous": sum(s["ambiguous"] for s in ok) / max(n, 1),
        "precision": (1 - len(wrong) / len(ver)) if ver else float("nan"),
        "wrong_verified": len(wrong),
        "n_verified": len(ver),
        "seconds": time.perf_counter() - t0,
        "ms_per_scan": float(np.mean([s["ms"] for s in ok])) if ok else float("nan"),
        "per_scan": scans,
    }


def main(argv: list[str] | None = None) -> int:
    from binpose.predictor import Predictor
    from binpose.pretrained import resolve_checkpoint

    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--checkpoint", default="pretrained")
    ap.add_argument("--data", type=Path, default=Path("data/conditions"))
    ap.add_argument("--roots", nargs="+", default=list(ROOTS), choices=ROOTS)
    ap.add_argument("--scenes", type=int, default=24, help="scenes per cond-* root")
    ap.add_argument("--scans", type=int, default=5, help="scans per scene of a cond-* root")
    ap.add_argument(
        "--limit",
        type=int,
        default=None,
        help="at most this many scans per cond-* root (real-test-poses and held-out: all)",
    )
    ap.add_argument(
        "--positions-only",
        action="store_true",
        help="drop every scan's intensity map first (a depth camera's XYZ-only scan): "
        "'pretrained' then answers with its positions-only companion",
    )
    ap.add_argument(
        "--no-box-search",
        action="store_true",
        help="refine without the box hypotheses from the scan (RefineConfig.box_search=None): "
        "the refinement as it was before them, for a comparison in the same run",
    )
    ap.add_argument("--out", type=Path, default=Path("docs/bench/conditions.md"))
    args = ap.parse_args(argv)

    predictor = Predictor.from_checkpoint(resolve_checkpoint(args.checkpoint))
    if args.no_box_search:
        predictor.refine_config = dataclasses.replace(predictor.refine_config, box_search=None)
    rows = {}
    for name in args.roots:
        root = args.data / name
        simulate(name, root, args.scenes, args.scans)
        limit = args.limit if name.startswith("cond-") else None
        rows[name] = evaluate(predictor, root, limit, args.positions_only)
        r = rows[name]
        print(
            f"{name:16s} n={r['scans']:4d} net {r['net_mean']:6.2f}/{r['net_median']:5.2f} deg "
            f"t {r['net_t_median']:6.1f} mm  <2deg {r['lt2']:.1%}  verified {r['verified']:.1%} "
            f"ambiguous {r['ambiguous']:.1%}  precision {r['precision']:.2%}  "
            f"wrong verified {r['wrong_verified']}  ({r['seconds']:.0f} s)",
            flush=True,
        )
    write(args, predictor, rows)
    return 0


def write(args: argparse.Namespace, predictor, rows: dict) -> None:
    """The Markdown table at ``--out`` and the JSON (with every scan) beside it."""
    pooled_v = sum(r["n_verified"] for r in rows.values())
    pooled_w = sum(r["wrong_verified"] for r in rows.values())
    cmd = "    .venv/bin/python bench/bench_conditions.py --checkpoint " + str(args.checkpoint)
    if args.data != Path("data/conditions"):
        cmd += f" --data {args.data}"
    if list(args.roots) != list(ROOTS):
        cmd += " --roots " + " ".join(args.roots)
    if args.limit is not None:
        cmd += f" --limit {args.limit}"
    if args.positions_only:
        cmd += " --positions-only"
    if args.no_box_search:
        cmd += " --no-box-search"
    if args.out != Path("docs/bench/conditions.md"):
        cmd += f" --out {args.out}"
    dropped = " Every scan's intensity map was dropped (`--positions-only`)."
    lines = [
        "# Held-out conditions (`bench/bench_conditions.py`)",
        "",
        f"Command (from the repository root; roots simulated under `{args.data}` once):",
        "",
        cmd,
        "",
        f"Model: `{args.checkpoint}` (weights fingerprint `{predictor.checkpoint.fingerprint}`), "
        "`--refine icp`, its calibration. The module docstring says what each root is; correct "
        "means < 5 deg and < 10 mm." + (dropped if args.positions_only else ""),
        "",
        "| root | scans | network mean / median deg | network t median mm | < 2 deg refined "
        "| verified | ambiguous | verified precision | wrong verified | ms / scan |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in rows.items():
        prec = "n/a" if r["n_verified"] == 0 else f"{r['precision']:.1%}"
        lines.append(
            f"| {name} | {r['scans']} | {r['net_mean']:.2f} / {r['net_median']:.2f} | "
            f"{r['net_t_median']:.1f} | {r['lt2']:.1%} | {r['verified']:.1%} | "
            f"{r['ambiguous']:.1%} | {prec} | {r['wrong_verified']} | {r['ms_per_scan']:.0f} |"
        )
    pooled = 1 - pooled_w / pooled_v if pooled_v else float("nan")
    lines += [
        "",
        f"Pooled verified precision: {pooled:.2%} ({pooled_v - pooled_w} of {pooled_v} verified "
        f"poses correct, {pooled_w} wrong).",
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    args.out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
