"""``binpose train`` as a library call: several heads and seeds, one model each.

Layout of the output folder::

    OUT/<config-name>/{best.pt,last.pt,metrics.csv,curves.png}          (--seeds 1)
    OUT/<config-name>/seed<S>/{best.pt,last.pt,metrics.csv,curves.png}  (--seeds K > 1)
    OUT/summary.csv, OUT/summary.json   best-validation metrics per run, mean ± std per head
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from binpose.data.spec import CHANNEL_SETS
from binpose.errors import BinposeError
from binpose.io_utils import atomic_write_text
from binpose.jsontypes import JsonDict
from binpose.rotations import CONFIGS, get_config
from binpose.rotations.representations import BIN_DECODES
from binpose.symmetry import BIN_SYMMETRY
from binpose.training.choices import SELECT_BY
from binpose.training.protocols import get_protocol

if TYPE_CHECKING:
    from binpose.checkpoint import Checkpoint
    from binpose.data.augment import AugmentConfig
    from binpose.rotations.configs import RotationConfig
    from binpose.training.data_setup import TrainingData
    from binpose.training.distributed import DistInfo
    from binpose.training.loop import FitSettings

__all__ = [
    "DEFAULT_HEADS",
    "TrainOptions",
    "resolve_device",
    "resolve_heads",
    "resolve_precision",
    "train_runs",
]

DEFAULT_HEADS = ("11", "15", "18", "19", "20")
"""The paper's five best heads (A-A 4D L2, Stereo 5D e_RE, GS 6D e_RE / L2+L2 / e_TE+e_TE)."""

DEFAULT_SIZE = (128, 96)
"""Default network input (width, height) px: see docs/benchmarks.md, "Training recipe"."""
DEFAULT_CHANNELS = "auto"
"""Default input channels (auto: xyzin when every scan has an intensity image, else xyzn)."""

RUN_FILES = ("best.pt", "last.pt", "metrics.csv", "curves.png")


@dataclass
class TrainOptions:
    """Every choice of one ``binpose train`` call (the CLI flags, with their defaults).

    See ``binpose train --help`` for the meaning of each; ``auto`` values are resolved by
    :func:`train_runs`. ``None`` for ``heads``, ``width``, ``height`` and ``channels``
    means the ``--init`` checkpoint's value where one is given, else :data:`DEFAULT_HEADS`,
    :data:`DEFAULT_SIZE` and :data:`DEFAULT_CHANNELS` (see :meth:`resolved`).

    ``standardize=False`` feeds the channels as they are (an ``InputSpec`` with mean 0 and
    std 1, :meth:`~binpose.data.InputSpec.unstandardized`); with ``--init`` the initial
    checkpoint's spec is kept either way. ``protocol`` names the preset the options were
    built from and ``protocol_overrides`` the preset keys the user gave other values: build
    both with :meth:`for_protocol` (a run refuses options that contradict their protocol).
    """

    train_roots: list[str]
    out: str = "runs/train"
    heads: list[str] | None = None
    real_only: bool = False
    epochs: int = 200
    width: int | None = None
    height: int | None = None
    channels: str | None = None
    batch_size: int = 16
    lr: float = 1e-3
    seed: int = 0
    seeds: int = 1
    resume: bool = False
    overwrite: bool = False
    weights: str | None = None
    trunk: str = "layer3"
    head_type: str = "linear"
    translation: bool = True
    translation_weight: float = 1.0
    augment: bool = True
    workers: int = 0
    precision: str = "auto"
    device: str = "auto"
    progress: bool = True
    schedule: str = "cosine"
    warmup_epochs: float = 1.0
    symmetry_loss: str = "canonical"
    init: str | None = None
    standardize: bool = True
    select_by: str = "error"
    bin_decode: str = "soft"
    protocol: str = "default"
    protocol_overrides: list[str] = field(default_factory=list)

    @classmethod
    def for_protocol(cls, name: str, **explicit: object) -> TrainOptions:
        """The options of protocol ``name`` with the ``explicit`` ones on top.

        Args:
            name: a key of :data:`binpose.training.protocols.PROTOCOLS` (``default``,
                ``paper``).
            explicit: the fields the user gave (``train_roots`` among them); a field not
                given takes the preset's value, else the dataclass default.

        Raises:
            BinposeError: an unknown protocol.

        Example:
            >>> opts = TrainOptions.for_protocol("paper", train_roots=["data"], batch_size=8)
            >>> opts.batch_size, opts.width, opts.protocol_overrides
            (8, 258, ['batch_size'])
        """

        protocol = get_protocol(name)
        values, overridden = protocol.apply(explicit)
        return cls(**values, protocol=protocol.name, protocol_overrides=list(overridden))

    def to_dict(self) -> JsonDict:
        return asdict(self)

    def resolved(self, init_ckpt: Checkpoint | None = None) -> TrainOptions:
        """A copy with every ``None`` default filled (from ``init_ckpt`` where given)."""
        import dataclasses

        if init_ckpt is not None:
            spec = init_ckpt.input_spec
            heads, size, channels = (
                [init_ckpt.config.name],
                (spec.width, spec.height),
                spec.channels,
            )
        else:
            heads, size, channels = list(DEFAULT_HEADS), DEFAULT_SIZE, DEFAULT_CHANNELS
        return dataclasses.replace(
            self,
            heads=list(self.heads) if self.heads else heads,
            width=size[0] if self.width is None else self.width,
            height=size[1] if self.height is None else self.height,
            channels=channels if self.channels is None else self.channels,
        )


def resolve_device(device: str, local_rank: int = 0) -> str:
    """``auto`` -> ``cuda`` when a GPU is visible, else ``cpu``; ranks get their own GPU."""
    import torch

    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda":
        if not torch.cuda.is_available():
            raise BinposeError("--device cuda: no CUDA GPU is visible to torch")
        device = f"cuda:{local_rank % torch.cuda.device_count()}"
    elif device != "cpu" and not device.startswith("cuda:"):
        raise BinposeError(f"--device must be auto, cpu or cuda, got {device!r}")
    return device


def bf16_supported(device: str) -> bool:
    """Whether bf16 runs natively on ``device``: an Ampere+ GPU, or a CPU with AVX512-BF16
    or AMX (oneDNN then uses bf16 instructions; elsewhere bf16 is emulated and slow)."""
    import torch

    if device.startswith("cuda"):
        return bool(torch.cuda.is_bf16_supported())
    cpu = getattr(torch, "cpu", None)
    checks = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    try:
        return any(bool(getattr(cpu, name)()) for name in checks if hasattr(cpu, name))
    except RuntimeError:  # pragma: no cover - exotic builds
        return False


def resolve_precision(precision: str, device: str) -> str:
    """``auto`` -> bf16 autocast where bf16 is native (see :func:`bf16_supported`), else fp32.

    Measured on the development CPU (AMX): bf16 + channels-last trains 2-3.9x faster than
    fp32 per CPU second with no loss of validation accuracy on a small run
    (docs/bench/training.md); ``--precision fp32`` opts out.
    """
    if precision not in ("auto", "fp32", "bf16"):
        raise BinposeError(f"--precision must be auto, fp32 or bf16, got {precision!r}")
    if precision == "auto":
        return "bf16" if bf16_supported(device) else "fp32"
    return precision


def resolve_heads(heads: Sequence[str | int]) -> list[RotationConfig]:
    """Rotation configs for paper ids or names (``18``, ``gs6d-ere``), duplicates dropped.

    Raises:
        BinposeError: an unknown id or name, listing the known ones.
    """

    out, seen = [], set()
    for h in heads:
        try:
            cfg = get_config(h)
        except (KeyError, ValueError) as exc:
            known = ", ".join(f"{c.id} {c.name}" for c in CONFIGS.values())
            raise BinposeError(f"unknown head {h!r}; choose a paper id or name: {known}") from exc
        if cfg.id not in seen:
            seen.add(cfg.id)
            out.append(cfg)
    if not out:
        raise BinposeError("no head to train (give --head ID|NAME ...)")
    return out


def _fmt_stat(values: list[float], fmt: str) -> str:
    vals = [v for v in values if v is not None and not math.isnan(v)]
    if not vals:
        return "-"
    if len(vals) == 1:
        return format(vals[0], fmt)
    mean = sum(vals) / len(vals)
    std = math.sqrt(sum((v - mean) ** 2 for v in vals) / (len(vals) - 1))
    return f"{format(mean, fmt)} ± {format(std, fmt)}"


SUMMARY_KEYS = (
    ("mean", "Mean", ".2f"),
    ("median", "Median", ".2f"),
    ("maa5", "mAA(5°)", ".2f"),
    ("maa10", "mAA(10°)", ".2f"),
    ("maa20", "mAA(20°)", ".2f"),
    ("t_mean_mm", "t mean mm", ".1f"),
)


def summary_table(rows: list[JsonDict]) -> str:
    """The paper's table over the runs' best-validation metrics (mean ± std over seeds)."""
    by_head: dict[int, list[JsonDict]] = {}
    for r in rows:
        by_head.setdefault(r["config_id"], []).append(r)
    header = ["Id", "Representation", "Loss", "Seeds", "Best ep."] + [k[1] for k in SUMMARY_KEYS]
    lines = []
    for _cid, rs in by_head.items():
        first = rs[0]
        cells = [
            str(first["config_id"]),
            first["representation"],
            first["loss_label"],
            str(len(rs)),
            _fmt_stat([float(r["best_epoch"]) for r in rs], ".0f"),
        ]
        for key, _, fmt in SUMMARY_KEYS:
            cells.append(_fmt_stat([r["best_val"].get(key) for r in rs], fmt))
        lines.append(cells)
    widths = [max(len(h), *(len(c[i]) for c in lines)) for i, h in enumerate(header)]
    out = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    out.append("  ".join("-" * w for w in widths))
    out += ["  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) for cells in lines]
    return "\n".join(out)


def _write_summary(out: Path, rows: list[JsonDict]) -> None:
    import csv
    import io

    atomic_write_text(out / "summary.json", json.dumps(rows, indent=2) + "\n")
    buf = io.StringIO()
    cols = ["config_id", "config", "representation", "loss_label", "seed", "best_epoch"]
    cols += [k[0] for k in SUMMARY_KEYS] + ["t_median_mm", "epochs", "seconds", "run_dir"]
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        v = {**r, **r["best_val"]}
        w.writerow(["" if v.get(c) is None else v.get(c) for c in cols])
    atomic_write_text(out / "summary.csv", buf.getvalue())


def _prepare_run_dir(run_dir: Path, opts: TrainOptions) -> None:
    """Refuse to mix a new run into an old one unless --resume or --overwrite says how."""
    present = [f for f in RUN_FILES if (run_dir / f).exists()]
    if opts.resume or not present:
        return
    if not opts.overwrite:
        raise BinposeError(
            f"{run_dir} already holds a training run ({', '.join(present)}); pass --resume "
            "to continue it, --overwrite to start it again, or choose another --out"
        )
    for f in present:
        (run_dir / f).unlink()


def _check_protocol(opts: TrainOptions) -> None:
    """Refuse options whose values contradict the protocol they name (built by hand rather
    than by :meth:`TrainOptions.for_protocol`): the record in the checkpoints would lie."""

    protocol = get_protocol(opts.protocol)
    unknown = sorted(set(opts.protocol_overrides) - set(protocol.settings))
    if unknown:
        raise BinposeError(f"protocol {protocol.name!r} sets no {', '.join(unknown)}")
    differ = [
        f"{k} {getattr(opts, k)!r} (the preset's is {v!r})"
        for k, v in protocol.settings.items()
        if k not in opts.protocol_overrides and getattr(opts, k) != v
    ]
    if differ:
        raise BinposeError(
            f"options name protocol {protocol.name!r} but differ from it without being "
            f"listed as overridden: {'; '.join(differ)} (build them with "
            "TrainOptions.for_protocol)"
        )


def _check_options(opts: TrainOptions) -> None:
    """Refuse resolved options no run can use (one message naming the flag)."""

    assert opts.width is not None and opts.height is not None and opts.channels is not None
    if opts.seeds < 1:
        raise BinposeError(f"--seeds must be >= 1, got {opts.seeds}")
    if not (opts.warmup_epochs >= 0 and math.isfinite(opts.warmup_epochs)):
        raise BinposeError(f"--warmup-epochs must be a number >= 0, got {opts.warmup_epochs}")
    if opts.epochs < 1 or opts.batch_size < 1 or opts.width < 8 or opts.height < 8:
        raise BinposeError(
            "--epochs and --batch-size must be >= 1, --width/--height >= 8 px "
            f"(got {opts.epochs}, {opts.batch_size}, {opts.width}x{opts.height})"
        )
    if opts.channels != "auto" and opts.channels not in CHANNEL_SETS:
        raise BinposeError(
            f"--channels must be auto or one of {', '.join(CHANNEL_SETS)}, got {opts.channels!r}"
        )
    if opts.select_by not in SELECT_BY:
        raise BinposeError(
            f"--select-by must be one of {', '.join(SELECT_BY)}, got {opts.select_by!r}"
        )
    if opts.bin_decode not in BIN_DECODES:
        raise BinposeError(
            f"--bin-decode must be one of {', '.join(BIN_DECODES)}, got {opts.bin_decode!r}"
        )
    if opts.weights is not None and not Path(opts.weights).is_file():
        raise BinposeError(f"{opts.weights}: no such weights file (--weights)")
    _check_protocol(opts)


def _check_init_standardize(opts: TrainOptions, init_ckpt: Checkpoint | None) -> None:
    """``--no-standardize`` with ``--init``: the run keeps the initial spec, so it must
    already feed the raw channels."""
    if init_ckpt is None or opts.standardize or not init_ckpt.input_spec.standardized:
        return
    spec = init_ckpt.input_spec
    raise BinposeError(
        f"--init {opts.init} ({init_ckpt.path}) standardises its input (mean {spec.mean}, "
        f"std {spec.std}), this run asks for the raw channels (--no-standardize); a run "
        "keeps the initial checkpoint's input spec: pass --standardize"
    )


def _head_configs(opts: TrainOptions) -> list[RotationConfig]:
    """The run's rotation configs, their binned heads decoding as ``opts.bin_decode``."""
    configs = resolve_heads(opts.heads or [])
    return [cfg.with_bin_decode(opts.bin_decode) for cfg in configs]


def _describe(
    say: Callable[[str], None],
    opts: TrainOptions,
    data: TrainingData,
    configs: list[RotationConfig],
    init_ckpt: Checkpoint | None,
    device: str,
    precision: str,
    dist: DistInfo,
    read_s: float,
) -> None:
    """The start-up lines: the data, the model and its initialisation, device and optimiser."""
    s = data.summary
    say(
        f"data: {s['n_train']} training + {s['n_val']} validation scans "
        f"({'real only' if opts.real_only else 'real + synthetic'}, "
        f"{s['n_synthetic_train']} synthetic in training) from {', '.join(s['train_roots'])}; "
        f"input {opts.width}x{opts.height} {data.spec.channels}"
        f"{'' if data.spec.standardized else ' (raw, not standardised)'}; "
        f"read in {read_s:.1f} s"
    )
    init = f"ImageNet weights from {opts.weights}" if opts.weights else "random initialisation"
    if init_ckpt is not None:
        init = f"the weights of {init_ckpt.path} (--init {opts.init})"
    say(
        f"model: ResNet18 {opts.trunk} trunk, {opts.head_type} heads, "
        f"{data.spec.num_channels} input channels, {init}; "
        f"translation head {'on' if opts.translation else 'off'}"
    )
    world = f", {dist.world_size} processes ({dist.backend})" if dist.enabled else ""
    sched = (
        f"warm-up {opts.warmup_epochs:g} epoch(s) + cosine decay"
        if opts.schedule == "cosine"
        else "constant"
    )
    say(
        f"device: {device}, precision {precision}{world}; Adam lr {opts.lr:g} ({sched}); "
        f"symmetry: {opts.symmetry_loss} loss; best epoch by validation "
        f"{'loss' if opts.select_by == 'loss' else 'mean rotation error'}"
        + (
            " (pose-class heads are symmetric by construction)"
            if any(c.representation.symmetric for c in configs)
            else ""
        )
    )


def _run_meta(
    opts: TrainOptions,
    data: TrainingData,
    init_ckpt: Checkpoint | None,
    augment: AugmentConfig | None,
    seed: int,
    device: str,
    precision: str,
    dist: DistInfo,
) -> JsonDict:
    """The JSON-able run description stored in every checkpoint of one run."""
    import torch

    init = "imagenet" if opts.weights else "random"
    if init_ckpt is not None:
        init = f"checkpoint:{init_ckpt.fingerprint}"
    return {
        "args": opts.to_dict(),
        "seed": seed,
        "device": device,
        "precision": precision,
        "world_size": dist.world_size,
        "init": init,
        "augment": None if augment is None else augment.to_dict(),
        "data": data.summary,
        "data_fingerprint": data.fingerprint,
        "protocol": get_protocol(opts.protocol).record(opts),
        "torch": torch.__version__,
    }


def _fit_settings(opts: TrainOptions, seed: int, device: str, precision: str) -> FitSettings:
    from binpose.training.loop import FitSettings

    return FitSettings(
        epochs=opts.epochs,
        batch_size=opts.batch_size,
        lr=opts.lr,
        workers=opts.workers,
        device=device,
        precision=precision,
        # channels-last pays off with bf16 (oneDNN/AMX, tensor cores), not fp32
        channels_last=precision == "bf16",
        seed=seed,
        translation_weight=opts.translation_weight,
        progress=opts.progress,
        schedule=opts.schedule,
        warmup_epochs=opts.warmup_epochs,
        symmetry_loss=opts.symmetry_loss,
        select_by=opts.select_by,
    )


def _train_one(
    cfg: RotationConfig,
    seed: int,
    opts: TrainOptions,
    data: TrainingData,
    init_ckpt: Checkpoint | None,
    augment: AugmentConfig | None,
    device: str,
    precision: str,
    dist: DistInfo,
    say: Callable[[str], None],
) -> JsonDict:
    """Train one (head, seed) run into its folder; its summary row."""
    from binpose.model import build_model  # binpose.model.build: not at the CLI's start-up
    from binpose.training.distributed import barrier
    from binpose.training.loop import fit
    from binpose.training.rng import seed_everything

    out = Path(opts.out)
    run_dir = out / cfg.name if opts.seeds == 1 else out / cfg.name / f"seed{seed}"
    label = cfg.name if opts.seeds == 1 else f"{cfg.name}/seed{seed}"
    if dist.is_main:
        _prepare_run_dir(run_dir, opts)
    barrier(dist)
    seed_everything(seed)
    model = build_model(
        cfg,
        data.spec.num_channels,
        trunk=opts.trunk,
        head=opts.head_type,
        translation=opts.translation,
        weights_path=opts.weights,
        t_mean=data.t_mean,
        t_std=data.t_std,
    )
    if init_ckpt is not None:
        from binpose.training.init import init_state_dict

        model.load_state_dict(init_state_dict(init_ckpt, data.spec.channels))
    train_ds, val_ds = data.datasets(augment, seed)
    result = fit(
        model,
        cfg,
        train_ds,
        val_ds,
        run_dir,
        _fit_settings(opts, seed, device, precision),
        input_spec=data.spec,
        symmetry=BIN_SYMMETRY,
        meta=_run_meta(opts, data, init_ckpt, augment, seed, device, precision, dist),
        dist=dist,
        resume=opts.resume,
        log=say,
        name=label,
    )
    loss_txt = f"val loss {result.best.get('loss', float('nan')):.4f}, "
    say(
        f"{label}: best epoch {result.best_epoch} ("
        f"{loss_txt if opts.select_by == 'loss' else ''}val mean "
        f"{result.best.get('mean', float('nan')):.2f}°) -> {result.best_path}"
    )
    return {
        "config_id": cfg.id,
        "config": cfg.name,
        "representation": cfg.representation.label,
        "loss_label": cfg.loss_label,
        "seed": seed,
        "best_epoch": result.best_epoch,
        "best_val": result.best,
        "epochs": len(result.history),
        "seconds": round(result.seconds, 2),
        "precision": precision,
        "run_dir": str(run_dir),
        "best_path": str(result.best_path),
    }


def _say_protocol(say: Callable[[str], None], opts: TrainOptions) -> None:
    """The protocol block at start (nothing for the default protocol)."""

    lines = get_protocol(opts.protocol).describe(opts)
    if lines:
        say("\n".join(lines))


def train_runs(opts: TrainOptions, log: Callable[[str], None] = print) -> list[JsonDict]:
    """Train every (head, seed) of ``opts``; returns one summary row per run.

    Rows: ``config_id``, ``config``, ``representation``, ``loss_label``, ``seed``,
    ``best_epoch``, ``best_val`` (mean/median/mAA/t errors), ``run_dir``, ``best_path``.

    Raises:
        BinposeError: bad options, missing data, unknown heads, an unresumable run.
    """
    import dataclasses

    import torch

    from binpose.data import AugmentConfig
    from binpose.training.data_setup import prepare_training_data
    from binpose.training.distributed import init_distributed, shutdown, torchrun_env

    init_ckpt = None
    if opts.init is not None:
        from binpose.training.init import load_init_checkpoint

        init_ckpt = load_init_checkpoint(opts.init)
    opts = opts.resolved(init_ckpt)
    assert opts.width is not None and opts.height is not None and opts.channels is not None
    assert opts.heads is not None
    _check_options(opts)
    _check_init_standardize(opts, init_ckpt)
    configs = _head_configs(opts)
    if init_ckpt is not None:
        from binpose.training.init import check_init_compatible

        check_init_compatible(init_ckpt, opts, configs)
    local_rank = int(os.environ.get("LOCAL_RANK", "0")) if torchrun_env() else 0
    device = resolve_device(opts.device, local_rank)
    precision = resolve_precision(opts.precision, device)
    dist = init_distributed(device)
    say = log if dist.is_main else (lambda _msg: None)
    if device.startswith("cuda"):
        torch.backends.cudnn.benchmark = True
    try:
        _say_protocol(say, opts)
        t0 = time.perf_counter()
        init_spec = None if init_ckpt is None else init_ckpt.input_spec
        if init_spec is not None and opts.channels not in (None, "auto", init_spec.channels):
            # a subset of the initial channels: their statistics (and filters) are kept
            init_spec = init_spec.with_channels(str(opts.channels))
        data = prepare_training_data(
            opts.train_roots,
            width=opts.width,
            height=opts.height,
            # fine-tuning keeps the channels, resize rule and normalisation statistics the
            # initial weights were trained with
            channels=opts.channels if init_spec is None else init_spec.channels,
            real_only=opts.real_only,
            progress=opts.progress and dist.is_main,
            spec=init_spec,
        )
        if init_spec is None and not opts.standardize:
            # the statistics were computed (cheap, from the cache) and are not used
            data = dataclasses.replace(data, spec=data.spec.unstandardized())
        read_s = time.perf_counter() - t0
        _describe(say, opts, data, configs, init_ckpt, device, precision, dist, read_s)
        augment = AugmentConfig() if opts.augment else None
        seeds = [opts.seed + k for k in range(opts.seeds)]
        rows = [
            _train_one(cfg, seed, opts, data, init_ckpt, augment, device, precision, dist, say)
            for cfg in configs
            for seed in seeds
        ]
        if dist.is_main:
            out = Path(opts.out)
            _write_summary(out, rows)
            say("\nbest validation epoch per run (symmetry-aware rotation error, degrees):")
            say(summary_table(rows))
            say(f"\nsummary: {out / 'summary.csv'}  checkpoints: {out}/<config>/best.pt")
        return rows
    finally:
        shutdown(dist)
