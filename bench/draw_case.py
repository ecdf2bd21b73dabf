"""Draw one scan's poses over its intensity image: to look at a failure, not only a mean.

    .venv/bin/python bench/draw_case.py SCENE/scan_002.txt \
        --out docs/bench/conditions_failure_dark.png [--checkpoint pretrained]

The scan is predicted once (``--refine icp``); the bin model's surface (the scene's
``bin.stl``) is sampled and projected through the pinhole fitted to the scan at the
annotation (green), the network's pose (orange) and the final pose (red), over the
intensity image (or the depth, without one), with the errors and the verification's
verdict written on top. The image is 3x the scan's size (nearest-neighbour).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("scan", type=Path, help="an annotated scan_NNN.txt")
    ap.add_argument("--out", type=Path, required=True, help="the PNG to write")
    ap.add_argument("--checkpoint", default="pretrained")
    ap.add_argument("--points", type=int, default=6000, help="model points drawn per pose")
    args = ap.parse_args(argv)

    from binpose._deps import import_cv2
    from binpose.pose import Pose
    from binpose.predictor import Predictor
    from binpose.refine.bin_model import load_bin_model, sample_bin_model
    from binpose.scans import read_scan
    from binpose.scans.pinhole import fit_pinhole

    cv2 = import_cv2()
    scan = read_scan(args.scan)
    if scan.T_cam_bin is None:
        print(f"error: {args.scan}: no annotation to compare with", file=sys.stderr)
        return 2
    predictor = Predictor.from_checkpoint(args.checkpoint)
    pose = predictor.predict(scan, refine="icp")
    truth = Pose.from_transform(scan.T_cam_bin, "annotation", symmetry=predictor.symmetry)
    pin = fit_pinhole(scan.xyz, scan.valid)
    if pin is None:
        print(f"error: {args.scan}: no pinhole explains the pixel grid", file=sys.stderr)
        return 2
    model = load_bin_model(args.scan.parent / "bin.stl")
    pts, _ = sample_bin_model(model, args.points, seed=0)

    if scan.intensity is not None:
        gray = np.clip(scan.intensity * 255.0 / max(float(scan.intensity.max()), 1e-6), 0, 255)
    else:
        z = np.where(scan.valid, scan.xyz[..., 2], np.nan)
        lo, hi = np.nanpercentile(z, [2, 98])
        gray = np.nan_to_num(255.0 * (1.0 - (z - lo) / max(hi - lo, 1e-6)), nan=0.0)
    k = 3
    img = cv2.cvtColor(gray.astype(np.uint8), cv2.COLOR_GRAY2BGR)
    img = cv2.resize(img, None, fx=k, fy=k, interpolation=cv2.INTER_NEAREST)
    H, W = scan.valid.shape

    def draw(T: np.ndarray, color: tuple[int, int, int]) -> None:
        cam = pts @ T[:3, :3].T + T[:3, 3]
        ok = cam[:, 2] > 1.0
        u = (pin.fx * cam[ok, 0] / cam[ok, 2] + pin.cx) * k
        v = (pin.fy * cam[ok, 1] / cam[ok, 2] + pin.cy) * k
        inside = (u >= 0) & (u < W * k) & (v >= 0) & (v < H * k)
        img[v[inside].astype(int), u[inside].astype(int)] = color

    draw(truth.T_cam_bin, (0, 200, 0))
    draw(pose.network_pose.T_cam_bin, (0, 140, 255))
    draw(pose.T_cam_bin, (0, 0, 230))
    net, fin = pose.network_pose.errors_to(truth), pose.errors_to(truth)
    lines = [
        str(args.scan),
        f"green: annotation   orange: network ({net.rotation_deg:.1f} deg, "
        f"{net.translation_mm:.0f} mm)",
        f"red: final ({fin.rotation_deg:.1f} deg, {fin.translation_mm:.0f} mm), "
        f"{'network' if pose.refinement is None else pose.refinement.chosen.source}",
        f"verified {pose.verified}: {pose.unverified_reason or 'confidence above the threshold'}",
        f"valid pixels {100 * scan.valid_fraction:.0f} %",
    ]
    for i, text in enumerate(lines):
        cv2.putText(img, text, (8, 20 + 20 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 255, 255), 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), img)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
