"""``binpose train``: train rotation heads (and a translation head) on bin-dataset roots."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from binpose.cli import _outputs as shared
from binpose.data.spec import CHANNEL_SETS
from binpose.training.choices import SCHEDULES, SELECT_BY, SYMMETRY_LOSSES
from binpose.training.protocols import IMAGENET_NOTE_RANDOM, PAPER_PROTOCOL, PROTOCOLS
from binpose.training.runs import DEFAULT_HEADS, DEFAULT_SIZE, TrainOptions, train_runs

EPILOG = """\
Defaults (--protocol default) keep the rotation paper's Adam at learning rate 1e-3, 200 epochs,
the five best heads (11 aa4d-l2, 15 stereo5d-ere, 18 gs6d-ere, 19 gs6d-l2l2, 20 gs6d-eteete)
and ResNet18 cut after layer3, with binpose's recipe for the rest (input size and channels,
warm-up + cosine schedule, augmentation, a translation head); best.pt keeps the best
validation epoch. The split is the paper's: entry i of each training root validates when
i % 5 == 0.

On a CPU, 200 epochs x 5 heads takes hours. A quick look on 2 cores:
  binpose train data/sim --epochs 10 --width 128 --height 96 --head 18
Run --protocol paper on a GPU (picked automatically), or interrupt and continue with
--resume (same result as an uninterrupted run). --seeds 3 repeats each head with seeds
S, S+1, S+2 and reports mean ± std. Multi-process training:
  torchrun --nproc-per-node 2 -m binpose train data/sim ...   (gloo on the CPU)

Output: OUT/<config>/best.pt, last.pt, metrics.csv, curves.png (OUT/<config>/seed<S>/...
with --seeds > 1), and OUT/summary.csv / summary.json.

--protocol paper, the rotation paper's bin experiment as one preset; any flag you give wins
over it, and the run prints what it set and records it in its checkpoints (meta.protocol):
{paper}
  binpose train data/real --protocol paper --head 18 --weights resnet18.pth
"""


class _Unset:
    """The parse-time default of every option: tells a flag given from one left out."""

    def __repr__(self) -> str:
        return "<not given>"


UNSET: Any = _Unset()


def _as_flags(p: argparse.ArgumentParser, settings: dict[str, Any]) -> list[str]:
    """``settings`` (TrainOptions field -> value) as the flags of ``p`` that give them,
    one ``"--flag value"`` string each."""
    flags = {a.dest: a for a in p._actions if a.option_strings}
    out = []
    for key, value in settings.items():
        action = flags[key]
        if isinstance(action, argparse.BooleanOptionalAction):
            out.append(action.option_strings[0 if value else 1])
        else:
            shown = f"{value:g}" if isinstance(value, float) else str(value)
            out.append(f"{action.option_strings[0]} {shown}")
    return out


def _fill(words: list[str], first: str, rest: str, width: int = 92) -> str:
    """``words`` wrapped greedily to ``width``, never inside one word (a flag and its
    value stay together)."""
    lines, line = [], first + words[0]
    for w in words[1:]:
        if len(line) + 1 + len(w) > width:
            lines.append(line)
            line = rest + w
        else:
            line += " " + w
    return "\n".join([*lines, line])


def _epilog(p: argparse.ArgumentParser) -> str:
    """:data:`EPILOG` with the paper preset's flags and differences (from its one place,
    :mod:`binpose.training.protocols`)."""

    paper = PAPER_PROTOCOL
    items = [["sets", *_as_flags(p, dict(paper.settings))]]
    items += [f"not reproduced: {d}".split() for d in (IMAGENET_NOTE_RANDOM, *paper.differences)]
    return EPILOG.format(paper="\n".join(_fill(words, "  - ", "    ") for words in items))


HELP = "train rotation (+ translation) heads on bin-dataset roots"
DESCRIPTION = """\
Train one ResNet18 pose network per rotation head on one or more dataset roots
in the bin dataset's format. After every epoch a validation pass measures the
symmetry-aware rotation error (mean, median, mAA@5/10/20) and the translation
error (mm); best.pt keeps the epoch with the lowest mean rotation error (or, with
--select-by loss, the lowest validation loss)."""


def register(sub: argparse._SubParsersAction) -> None:
    d = TrainOptions(train_roots=[]).resolved()  # the defaults, defined once there
    p = shared.add_command(sub, "train", help=HELP, description=DESCRIPTION)
    _add_data_arguments(p, d)
    _add_input_arguments(p, d)
    _add_optimiser_arguments(p, d)
    _add_start_arguments(p, d)
    _add_model_arguments(p, d)
    _add_runtime_arguments(p, d)
    p.epilog = _epilog(p)
    _leave_defaults_unset(p)
    p.set_defaults(func=run)


def _leave_defaults_unset(p: argparse.ArgumentParser) -> None:
    """Every option parses to :data:`UNSET` when not given, so :func:`run` can tell the
    flags the user gave (they win over ``--protocol``) from the defaults (TrainOptions')."""
    for action in p._actions:
        # the positional roots are required; --head extends a list (None = not given)
        if action.dest in ("help", "heads") or action.required:
            continue
        action.default = UNSET


def _add_data_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """The roots, the output folder, the heads to train, the data filter and the epochs."""

    p.add_argument("train_roots", nargs="+", metavar="TRAIN_ROOT", help="dataset root(s)")
    p.add_argument(
        "--protocol",
        choices=tuple(PROTOCOLS),
        default="default",
        help="a preset of these flags: default (binpose's recipe) or paper (the rotation "
        "paper's bin experiment, see below); flags you give win over it (default default)",
    )
    p.add_argument("--out", default=d.out, help=f"output folder (default {d.out})")
    p.add_argument(
        "--head",
        dest="heads",
        nargs="+",
        action="extend",
        metavar="ID|NAME",
        default=None,
        help=(
            "rotation heads by paper id or name; any config of binpose.rotations.CONFIGS, "
            "the beyond-the-paper 21-23 included "
            f"(default: the five best, {' '.join(DEFAULT_HEADS)}; with --init, its head); "
            "24 binsym9d-l2 is the bin's continuous pose-class head"
        ),
    )
    p.add_argument(
        "--real-only", action="store_true", help="train on real scans only (drop synthetic scenes)"
    )
    p.add_argument(
        "--epochs", type=int, default=d.epochs, help=f"epochs (default {d.epochs}, the paper's)"
    )


def _add_input_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """The network input: size and channels."""

    p.add_argument(
        "--width",
        type=int,
        default=None,
        help=f"input width px (default {DEFAULT_SIZE[0]}, or the --init checkpoint's)",
    )
    p.add_argument(
        "--height",
        type=int,
        default=None,
        help=f"input height px (default {DEFAULT_SIZE[1]}, or the --init checkpoint's)",
    )
    p.add_argument(
        "--channels",
        choices=("auto", *CHANNEL_SETS),
        default=None,
        help="input channels: xyz (the paper), xyz + intensity (xyzi), either + surface "
        "normals from the organised cloud (xyzn, xyzin); auto = xyzin when every scan has an "
        f"intensity image, else xyzn (default {d.channels}, or the --init checkpoint's)",
    )
    p.add_argument(
        "--standardize",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="standardise each channel by the training split's mean and std over the valid "
        "pixels (default); --no-standardize feeds the raw channels (XYZ in mm, as the paper): "
        "the checkpoint's input spec then has mean 0 and std 1",
    )


def _add_optimiser_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """Batch, learning rate and its schedule, the symmetry-aware loss, the best epoch."""

    p.add_argument(
        "--batch-size", type=int, default=d.batch_size, help=f"batch size (default {d.batch_size})"
    )
    p.add_argument("--lr", type=float, default=d.lr, help=f"Adam learning rate (default {d.lr:g})")
    p.add_argument(
        "--schedule",
        choices=SCHEDULES,
        default=d.schedule,
        help="learning-rate schedule: constant (the paper) or cosine (linear warm-up, then "
        f"cosine decay to 1%% of --lr at the last epoch) (default {d.schedule})",
    )
    p.add_argument(
        "--warmup-epochs",
        type=float,
        default=d.warmup_epochs,
        metavar="E",
        help=f"linear warm-up of the cosine schedule, epochs (default {d.warmup_epochs:g})",
    )
    p.add_argument(
        "--symmetry-loss",
        choices=SYMMETRY_LOSSES,
        default=d.symmetry_loss,
        help="canonical: the loss against the bin paper's canonical label; min: the loss "
        f"minimised over the bin's symmetry group (default {d.symmetry_loss})",
    )
    p.add_argument(
        "--select-by",
        choices=SELECT_BY,
        default=d.select_by,
        help="which epoch best.pt keeps: error = the lowest validation mean rotation error; "
        "loss = the lowest validation loss (the training loss on the validation set, as the "
        f"paper's code) (default {d.select_by})",
    )


def _add_start_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """Where a run starts from: initial weights, seeds, resuming or overwriting."""
    p.add_argument(
        "--init",
        metavar="CHECKPOINT",
        default=None,
        help="start from a trained model's weights: a .pt file or 'pretrained' (the model "
        "shipped with binpose); the run keeps its head and input spec. Fine-tuning on "
        "your real scans: binpose train REAL_ROOT --real-only --init pretrained",
    )
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed (default {d.seed})")
    p.add_argument(
        "--seeds", type=int, default=d.seeds, help="runs per head with seeds S..S+K-1 (default 1)"
    )
    p.add_argument(
        "--resume", action="store_true", help="continue each run from its last.pt where present"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="start again where OUT/<config> holds a run"
    )
    p.add_argument(
        "--weights",
        metavar="PATH",
        default=None,
        help="torchvision resnet18 ImageNet state-dict file to start from "
        "(default: random initialisation)",
    )


def _add_model_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """The network: trunk, heads, translation, the binned heads' decoding."""

    p.add_argument(
        "--trunk",
        choices=("layer3", "full"),
        default=d.trunk,
        help="ResNet18 cut after layer3 (256 features, the paper) or full (512) (default layer3)",
    )
    p.add_argument(
        "--head-type",
        choices=("linear", "mlp"),
        default=d.head_type,
        help="linear heads (the paper) or a small MLP (the bin paper) (default linear)",
    )
    p.add_argument(
        "--translation",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="a translation head (default); --no-translation: rotation only, as the rotation paper",
    )
    p.add_argument(
        "--translation-weight",
        type=float,
        default=d.translation_weight,
        help="weight of the translation L1 loss on the normalised target (default 1)",
    )
    shared.add_bin_decode_arg(p, training=True)


def _add_runtime_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """Augmentation, data loading, precision, device, progress bars."""

    p.add_argument(
        "--augment",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="augment the training scans (default); --no-augment switches it off",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=d.workers,
        help="DataLoader worker processes (default 0: the scans are cached in memory, and "
        "loading in the training process was fastest on 2 cores)",
    )
    shared.add_precision_arg(
        p,
        default=d.precision,
        help="auto = bf16 autocast (+ channels-last) where bf16 is native (AVX512-BF16/AMX "
        "CPUs, Ampere+ GPUs; 2-4x faster on the CPU, same accuracy in our bench), else fp32 "
        "(default auto)",
    )
    shared.add_device_arg(
        p,
        default=d.device,
        choices=("auto", "cpu", "cuda"),
        help="auto = cuda when a GPU is visible (default auto)",
    )
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")


def explicit_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``TrainOptions`` fields the user gave on the command line (``--protocol`` aside).

    Every option parses to :data:`UNSET` when left out (``--head``: to None), so a flag
    given with its default value still counts as given.
    """
    import dataclasses

    names = {f.name for f in dataclasses.fields(TrainOptions)} - {"protocol"}
    given = {
        k: v
        for k, v in vars(args).items()
        if k in names and v is not UNSET and not (k == "heads" and v is None)
    }
    given["train_roots"] = [str(r) for r in args.train_roots]
    if "out" in given:
        given["out"] = str(given["out"])
    if "heads" in given:
        given["heads"] = [str(h) for h in given["heads"]]
    return given


def options_from_args(args: argparse.Namespace) -> TrainOptions:
    """The ``TrainOptions`` of a parsed ``binpose train`` command line: the ``--protocol``
    preset with the flags the user gave on top."""

    protocol = "default" if args.protocol is UNSET else args.protocol
    return TrainOptions.for_protocol(protocol, **explicit_options(args))


def run(args: argparse.Namespace) -> int:
    opts = options_from_args(args)
    try:
        train_runs(opts)
    except KeyboardInterrupt:
        print(
            "training interrupted: each run's last.pt holds its last finished epoch; "
            "continue with the same command and --resume",
            file=sys.stderr,
        )
        raise
    return 0
