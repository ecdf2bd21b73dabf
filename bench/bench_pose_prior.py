"""The simulator's scanner poses against the real dataset's: one KS distance per quantity.

    .venv/bin/python bench/bench_pose_prior.py   # --samples 3000; writes docs/bench/pose_prior.md

The real side: the real PhoXi scans of ``../shared/real-annotations/train_val_*.json``
(:func:`data_tools.simulator.prior.load_real_poses`; the test files are never read). The
simulated side: poses drawn by the simulator's samplers for bins of the real scans' size
classes, in the real scans' proportions and with the simulator's size jitter (+-10 %),
at the PhoXi's intrinsics (2064 x 1544, f = 2362). Four quantities per pose
(:func:`data_tools.simulator.prior.pose_stats`): the bin origin's distance, the tilt, the
image position of the bin's box centre (u and v, as shares of the image) and the share of
the box outside the image. Each row gives the two-sample Kolmogorov-Smirnov distance
(``scipy.stats.ks_2samp``) of one prior against the real scans; the issue's target is
<= 0.1 for the ``real`` prior. The ``legacy`` prior (the simulator before it) is the
baseline of the same run; ``real-train`` is the training presets' mix (25 % wide draws).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

QUANTITIES = ("distance_mm", "tilt_deg", "u", "v", "outside")


def draw(kind: str, n: int, seed: int) -> tuple[np.ndarray, list]:
    """``n`` poses (n, 4, 4) T_cam_bin of one prior and their bins."""
    from data_tools.simulator import REFERENCE_CAMERA, build_scene, sample_bin_spec
    from data_tools.simulator.prior import CameraPrior, load_real_poses, sample_prior_pose
    from data_tools.simulator.scene import sample_camera_pose

    real = load_real_poses()
    rng = np.random.default_rng(seed)
    prior = {
        "real": CameraPrior(kind="real"),
        "real-train": CameraPrior(kind="real", wide_share=0.25),
        "wide": CameraPrior(kind="wide"),
    }.get(kind)
    poses, specs = [], []
    for _ in range(n):
        name = real.bin_class[int(rng.integers(len(real)))]  # the real class mix
        spec = sample_bin_spec(rng, name, 0.1)
        if prior is None:  # legacy: the world-frame draw, read back as T_cam_bin
            scene = build_scene(rng, spec, clutter=False)
            T = sample_camera_pose(rng, scene, REFERENCE_CAMERA) @ scene.T_world_bin
        else:
            T = sample_prior_pose(rng, prior, spec, REFERENCE_CAMERA)
        poses.append(T)
        specs.append(spec)
    return np.array(poses), specs


def main(argv: list[str] | None = None) -> int:
    from scipy.stats import ks_2samp

    from data_tools.simulator import BIN_CLASSES
    from data_tools.simulator.prior import load_real_poses, pose_stats

    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--samples", type=int, default=3000, help="simulated poses per prior")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("docs/bench/pose_prior.md"))
    args = ap.parse_args(argv)

    real = load_real_poses()
    real_stats = pose_stats(real.transforms(), [BIN_CLASSES[c] for c in real.bin_class])
    rows = []
    for kind in ("legacy", "real", "real-train"):
        t0 = time.perf_counter()
        T, specs = draw(kind, args.samples, args.seed)
        stats = pose_stats(T, specs)
        ks = {q: float(ks_2samp(stats[q], real_stats[q]).statistic) for q in QUANTITIES}
        rows.append((kind, ks, stats, time.perf_counter() - t0))
        print(kind, " ".join(f"{q}={v:.3f}" for q, v in ks.items()), flush=True)

    def pct(a: np.ndarray) -> str:
        p = np.percentile(a, [5, 50, 95])
        return " / ".join(f"{x:.2f}" if abs(x) < 10 else f"{x:.0f}" for x in p)

    lines = [
        "# Scanner pose prior against the real scans (`bench/bench_pose_prior.py`)",
        "",
        "Command (from the repository root):",
        "",
        "    .venv/bin/python bench/bench_pose_prior.py "
        f"--samples {args.samples} --seed {args.seed}",
        "",
        f"Real side: {len(real)} real PhoXi scans of `train_val_small/large.json` "
        "(de-duplicated; synthetic scenes and the second camera's `2025_scene_*` left out). "
        f"Simulated side: {args.samples} poses per prior for bins of the real scans' classes in "
        "their proportions (sizes jittered ±10 %), at the PhoXi's intrinsics. The module "
        "docstring says what each quantity is. Target of issue 23: KS ≤ 0.1 each for the "
        "`real` prior; `legacy` is the simulator's earlier draw (the baseline of the same run).",
        "",
        "## KS distance to the real scans",
        "",
        "| prior | " + " | ".join(QUANTITIES) + " | worst |",
        "|---|" + "---:|" * (len(QUANTITIES) + 1),
    ]
    for kind, ks, _, _ in rows:
        lines.append(
            f"| {kind} | "
            + " | ".join(f"{ks[q]:.3f}" for q in QUANTITIES)
            + f" | {max(ks.values()):.3f} |"
        )
    lines += [
        "",
        "## 5th / 50th / 95th percentiles",
        "",
        "| quantity | real scans | " + " | ".join(k for k, *_ in rows) + " |",
        "|---|---|" + "---|" * len(rows),
    ]
    for q in QUANTITIES:
        lines.append(
            f"| {q} | {pct(real_stats[q])} | " + " | ".join(pct(s[q]) for _, _, s, _ in rows) + " |"
        )
    share = {k: float(np.mean(s["outside"] > 0)) for k, _, s, _ in rows}
    lines += [
        "",
        "Share of poses with part of the box outside the image: real scans "
        f"{np.mean(real_stats['outside'] > 0):.1%}; "
        + ", ".join(f"{k} {v:.1%}" for k, v in share.items())
        + ".",
        "",
    ]
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")
    worst = max(rows[1][1].values())
    return 0 if worst <= 0.1 else 1


if __name__ == "__main__":
    sys.exit(main())
