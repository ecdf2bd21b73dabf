"""Inference latency of the shipped pretrained model against today's input at the same size.

    .venv/bin/python bench/bench_inference.py --data data/recipe/test [--scans 40] [--repeats 3]

The issue's target: inference no slower than before at the same input size. Both sides go
through the one ``Predictor`` (``prepare_input`` + forward + decode, network alone) on the
same scans, alternately, ``--repeats`` times, best of each:

- **baseline**: a network of the same architecture with the input binpose used before the
  recipe (XYZ + intensity, 4 channels) at the pretrained model's size, its statistics taken
  from the checkpoint's (weights random: latency does not depend on them);
- **pretrained**: ``binpose/models/pretrained.pt`` as shipped.

Prints per-scan milliseconds (preprocess, inference, total) and the ratio pretrained /
baseline (goal <= 1.0, i.e. no slower).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def baseline_checkpoint(shipped, out: Path) -> Path:
    """A 4-channel (xyzi) checkpoint of the shipped model's head, size and trunk."""
    from binpose.checkpoint import save_checkpoint
    from binpose.data import InputSpec
    from binpose.model import build_model

    spec = shipped.input_spec
    if not spec.channel_names[:4] == ("x_mm", "y_mm", "z_mm", "intensity"):
        raise SystemExit(
            f"the baseline needs a model whose input starts with xyzi, got {spec.channels}"
        )
    cfg = shipped.config
    kw = shipped.model_kwargs
    base_spec = InputSpec(
        spec.width, spec.height, "xyzi", mean=spec.mean[:4], std=spec.std[:4], resize=spec.resize
    )
    model = build_model(cfg, 4, trunk=kw["trunk"], head=kw["head"], translation=kw["translation"])
    save_checkpoint(
        out,
        model,
        config=cfg,
        input_spec=base_spec.to_dict(),
        symmetry=shipped.symmetry,
        metrics={},
        meta={"note": "latency baseline"},
    )
    return out


def time_pass(predictor, scans) -> dict[str, float]:
    """One pass over ``scans``: per-scan mean ``preprocess``, ``inference`` and ``total`` ms."""
    parts = {"preprocess": 0.0, "inference": 0.0, "total": 0.0}
    t0 = time.perf_counter()
    for scan in scans:
        pose = predictor.predict(scan, refine="none")
        for k in ("preprocess", "inference"):
            parts[k] += pose.timing_ms[k]
    parts["total"] = (time.perf_counter() - t0) * 1000.0
    return {k: v / len(scans) for k, v in parts.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="a dataset root (scans to time)")
    ap.add_argument("--scans", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    import torch

    from binpose.checkpoint import load_checkpoint
    from binpose.evaluation import select_entries
    from binpose.predictor import Predictor
    from binpose.pretrained import PRETRAINED
    from binpose.scans import read_scan

    torch.set_num_threads(args.threads)
    scans = [read_scan(e.txt_path) for e in select_entries(args.data, "test")[: args.scans]]
    shipped = load_checkpoint(PRETRAINED)
    with tempfile.TemporaryDirectory() as tmp:
        base = Predictor.from_checkpoint(baseline_checkpoint(shipped, Path(tmp) / "base.pt"))
        pre = Predictor.from_checkpoint(PRETRAINED)
        results = {"baseline": [], "pretrained": []}
        for _ in range(args.repeats):  # alternate, so drifting load hits both alike
            results["baseline"].append(time_pass(base, scans))
            results["pretrained"].append(time_pass(pre, scans))
    best = {k: min(v, key=lambda r: r["total"]) for k, v in results.items()}
    spec = shipped.input_spec
    print(
        f"{len(scans)} scans of {args.data}, network input {spec.width}x{spec.height}, "
        f"{args.threads} torch threads, best of {args.repeats}"
    )
    for name, channels in (("baseline", "xyzi"), ("pretrained", spec.channels)):
        b = best[name]
        print(
            f"  {name:10s} ({channels:5s}) preprocess {b['preprocess']:.2f} ms  inference "
            f"{b['inference']:.2f} ms  total {b['total']:.2f} ms/scan"
        )
    ratio = best["pretrained"]["total"] / best["baseline"]["total"]
    print(f"  ratio pretrained / baseline (total per scan): {ratio:.3f} (goal <= 1.0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
