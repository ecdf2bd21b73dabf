"""Benchmark: decode + loss + backward of every rotation config on the CPU.

For each (representation, loss) config of ``binpose.rotations.CONFIGS`` this times one
training-step's worth of rotation work on a batch of raw outputs: ``cfg.loss(raw, R_gt)``
(which decodes where the loss needs a rotation) and ``loss.backward()``. It also times
``decode`` alone without autograd (the inference path). Rounds are interleaved (each
round calls every config once) so that machine load drifts hit all configs alike; the
figure is the median over rounds, and the ratio is against ``gs6d-ere`` (config 18)
measured in the same run.

Usage::

    .venv/bin/python bench/bench_rotations.py                 # batch 4096, 30 rounds
    .venv/bin/python bench/bench_rotations.py --threads 1 --rounds 50 --configs 18 19 21
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time

BASELINE = 18  # gs6d-ere


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--batch", type=int, default=4096, help="raw outputs per call")
    p.add_argument("--rounds", type=int, default=30, help="timed rounds (median reported)")
    p.add_argument("--warmup", type=int, default=3, help="untimed rounds first")
    p.add_argument(
        "--threads", type=int, default=None, help="torch threads (None: torch's default)"
    )
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.add_argument(
        "--configs", type=int, nargs="*", default=None, help="config ids (none given: all)"
    )
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    import roma
    import torch
    from tqdm import tqdm

    from binpose.rotations import CONFIGS, get_config

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    ids = sorted(set(args.configs or CONFIGS) | {BASELINE})
    if args.batch < 1 or args.rounds < 1:
        print("error: --batch and --rounds must be >= 1", file=sys.stderr)
        return 2
    try:
        cfgs = [get_config(i) for i in ids]
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    g = torch.Generator().manual_seed(args.seed)
    R_gt = roma.random_rotmat(args.batch, dtype=dtype, generator=g)
    raws = {
        c.id: torch.randn(args.batch, c.representation.dim, generator=g, dtype=dtype)
        .mul_(0.5)
        .requires_grad_(True)
        for c in cfgs
    }

    def train_call(c) -> float:
        raw = raws[c.id]
        t0 = time.perf_counter()
        loss = c.loss(raw, R_gt)
        loss.backward()
        dt = time.perf_counter() - t0
        raw.grad = None
        return dt

    def decode_call(c) -> float:
        raw = raws[c.id]
        with torch.no_grad():
            t0 = time.perf_counter()
            c.representation.decode(raw)
            return time.perf_counter() - t0

    times: dict[int, list[float]] = {c.id: [] for c in cfgs}
    dec: dict[int, list[float]] = {c.id: [] for c in cfgs}
    for r in tqdm(range(args.warmup + args.rounds), desc="rounds", file=sys.stderr):
        for c in cfgs:
            t, d = train_call(c), decode_call(c)
            if r >= args.warmup:
                times[c.id].append(t)
                dec[c.id].append(d)

    med = {i: statistics.median(v) * 1e3 for i, v in times.items()}
    med_dec = {i: statistics.median(v) * 1e3 for i, v in dec.items()}
    base = med[BASELINE]
    print(
        f"batch {args.batch}, {args.dtype}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread(s), {platform.processor() or platform.machine()}, "
        f"median of {args.rounds} interleaved rounds; ratio = time / gs6d-ere (id 18)\n"
    )
    print("| id | config | representation | loss | decode+loss+backward ms | ratio | decode ms |")
    print("|---:|---|---|---|---:|---:|---:|")
    for c in cfgs:
        print(
            f"| {c.id} | {c.name} | {c.representation.label} | {c.loss_label} | "
            f"{med[c.id]:.2f} | {med[c.id] / base:.2f} | {med_dec[c.id]:.2f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
