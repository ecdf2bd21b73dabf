"""Why the last-epoch validation error of short cube runs swings: a batch-norm diagnosis.

    .venv/bin/python bench/bench_cube_bn.py --data data/cube-random-64 [--configs 5,19]
        [--epochs 12] [--threads 2] [--out /tmp/cube-bn]

Trains each configuration with the ``cpu-small`` protocol (``--epochs`` sets its epoch
count) through :func:`synthetic.training.train_config`, one epoch per call (it resumes from
its ``last.pt``), and after every epoch scores the same model on the first ``--val``
validation images three ways:

- ``eval``: eval mode, the batch-norm running statistics (what the benchmark reports);
- ``batch-stats``: batch norm normalising with each validation batch's own statistics
  (train-mode batch norm, no update of the stored statistics);
- ``precise-bn``: the running statistics recomputed from ``--bn-images`` training images
  with the final weights (a cumulative average, momentum None), then eval mode.

If the swings come from running statistics that lag weights moving fast under Adam at a
constant rate, ``batch-stats`` and ``precise-bn`` stay close to the training error while
``eval`` jumps. Prints a table per configuration (degrees, mean e_RE over the images).
"""

from __future__ import annotations

import argparse
import copy
import tempfile
from pathlib import Path

import numpy as np
import torch

from binpose.metrics import rotation_error_deg
from binpose.model import build_model
from binpose.rotations import get_config
from synthetic.runner import parse_configs
from synthetic.training import (
    PROFILES,
    _predict,
    load_bench_data,
    recompute_batchnorm_stats,
    train_config,
    with_overrides,
)


def _batch_stats_predict(model, images, cfg, batch: int, bf16: bool) -> np.ndarray:
    """Predictions with every BatchNorm normalising by the batch's own statistics.

    A batch-norm layer without running statistics normalises by the batch's even in eval
    mode, so the benchmark's own :func:`synthetic.training._predict` does the rest.
    """
    m = copy.deepcopy(model)
    for mod in m.modules():
        if isinstance(mod, torch.nn.modules.batchnorm._BatchNorm):
            mod.track_running_stats = False  # use batch statistics, store nothing
            mod.running_mean = None
            mod.running_var = None
    return _predict(m, images, cfg, batch, torch.device("cpu"), bf16)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a 64-px dataset (generate)")
    ap.add_argument("--configs", default="5,19", help="configuration ids (default: 5,19)")
    ap.add_argument("--epochs", type=int, default=12, help="epochs (default: 12)")
    ap.add_argument("--val", type=int, default=1000, help="validation images scored")
    ap.add_argument("--bn-images", type=int, default=1024, help="images for precise BN")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (default: 2)")
    ap.add_argument("--out", type=Path, default=None, help="run folder (default: a temp dir)")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    # one epoch more than scored, so that last.pt (the model to diagnose) still exists
    # after the last scored epoch (train_config removes it when the protocol is done)
    protocol = with_overrides(PROFILES["cpu-small"], epochs=args.epochs + 1)
    data = load_bench_data(args.data, protocol, progress=False)
    val_images, R_val = data.images["val"][: args.val], data.rotations["val"][: args.val]
    bn_images = data.images["train"][: args.bn_images]
    out = args.out or Path(tempfile.mkdtemp(prefix="cube-bn-"))
    print(f"protocol: {protocol}\nruns in {out}\n")
    for cid in parse_configs(args.configs):
        cfg = get_config(cid)
        run_dir = out / f"{cid:02d}-{cfg.name}"
        print(f"## {cid} {cfg.representation.label} {cfg.loss_label}\n")
        print("| epoch | train (batch stats, train mode) | eval | batch-stats | precise-bn |")
        print("|---:|---:|---:|---:|---:|")
        rows = []
        for epoch in range(1, args.epochs + 1):
            train_config(cfg, data, protocol, run_dir, progress=False, epoch_budget=1)
            state = torch.load(run_dir / "last.pt", map_location="cpu", weights_only=True)
            model = build_model(cfg, 3, trunk=protocol.trunk, head=protocol.head,
                                translation=False)  # fmt: skip
            model.load_state_dict(state["model"])
            model = model.to(memory_format=torch.channels_last)
            h = state["history"][-1]
            ev = rotation_error_deg(
                _predict(model, val_images, cfg, 256, torch.device("cpu"), protocol.bf16),
                R_val,
            ).mean()
            bs = rotation_error_deg(
                _batch_stats_predict(model, val_images, cfg, protocol.batch_size, protocol.bf16),
                R_val,
            ).mean()
            pbn_model = copy.deepcopy(model)
            recompute_batchnorm_stats(
                pbn_model, bn_images, protocol.batch_size, torch.device("cpu"), protocol.bf16
            )
            pbn = rotation_error_deg(
                _predict(pbn_model, val_images, cfg, 256, torch.device("cpu"), protocol.bf16),
                R_val,
            ).mean()
            rows.append((epoch, h["train_mean_deg"], ev, bs, pbn))
            print(f"| {epoch} | {h['train_mean_deg']:.2f} | {ev:.2f} | {bs:.2f} | {pbn:.2f} |",
                  flush=True)  # fmt: skip
        if rows:
            a = np.array(rows)
            print(
                f"\nspread over epochs {int(a[0, 0])}-{int(a[-1, 0])} (max - min of the last "
                f"{min(4, len(a))}): eval {np.ptp(a[-4:, 2]):.1f}°, batch-stats "
                f"{np.ptp(a[-4:, 3]):.1f}°, precise-bn {np.ptp(a[-4:, 4]):.1f}°\n"
            )


if __name__ == "__main__":
    main()
