"""Train and evaluate one rotation configuration on a generated cube dataset.

The paper's protocol (``cube-benchmark.md``): ResNet18 cut after ``layer3`` with global
average pooling and one linear head (``binpose.model.build_model``), the image scaled to
[0, 1] as pixel / 256 (no ImageNet normalisation), Adam with learning rate 1e-3, batch
128, 100 epochs, the model after the last epoch evaluated on the test set. A
:class:`BenchProtocol` holds these numbers; :data:`PROFILES` has the paper's and a smaller one
for CPUs.

Fair comparison: for one seed every configuration starts from the same trunk weights
(``torch.manual_seed(seed)`` just before ``build_model``) and sees the same batches in
the same order (one ``torch.Generator`` seeded with ``seed`` shuffles each epoch).

Resumable: after every epoch the model, optimiser, generator state and history are saved
to ``last.pt`` (atomically, :func:`binpose.training.core.save_train_state`: the resume
layout of the bin trainer's checkpoints); a re-run continues from there, and a configuration whose
``result.json`` exists is skipped.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from binpose._deps import import_cv2
from binpose.errors import BinposeError
from binpose.io_utils import atomic_write, atomic_write_text
from binpose.jsontypes import JsonDict
from binpose.metrics import rotation_error_deg, summarize_rotation_errors
from binpose.model import build_model
from binpose.rotations import get_config
from binpose.symmetry import NO_SYMMETRY
from synthetic.sampling import nearest_rotation_deg
from synthetic.storage import image_path, read_labels, read_manifest

if TYPE_CHECKING:
    import torch

    from binpose.rotations.configs import RotationConfig
    from binpose.training.core import EpochSums, LossFn, ResumeState, StepSettings

__all__ = [
    "PROFILES",
    "BenchData",
    "BenchProtocol",
    "load_bench_data",
    "protocol_dict",
    "recompute_batchnorm_stats",
    "train_config",
]


@dataclass(frozen=True)
class BenchProtocol:
    """The training protocol of a benchmark run.

    Attributes:
        name: profile name.
        image_size: network input side in pixels (images are resized with area averaging
            when the dataset's differ).
        batch_size: training batch size.
        epochs: training epochs; the model after the last one is evaluated.
        lr: Adam learning rate.
        max_train: use at most this many training images (the first ones; None = all).
        max_val: at most this many validation images.
        max_test: at most this many test images.
        bf16: bfloat16 autocast for the forward pass (the loss is computed in float32).
        trunk: ``layer3`` (the paper) or ``full``.
        head: ``linear`` (the paper) or ``mlp``.
        precise_bn: before every evaluation (validation after each epoch, the test set),
            recompute the batch-norm statistics from this many training images (the first
            ones) with the current weights; 0 keeps the running averages (the paper's
            rule). Training itself is unchanged (train-mode batch norm uses batch
            statistics); see ``docs/cube-benchmark.md`` for why short runs want it.
        bin_decode: how the binned configurations (3, 4, 13, 14) decode their class
            logits: ``soft`` (binpose's circular soft mean) or ``argmax`` (the paper's code:
            the most likely class at test time, config 3 trained through the plain mean of
            the bin centres over [0, 360) deg); no effect on the other configurations.
    """

    name: str
    image_size: int = 256
    batch_size: int = 128
    epochs: int = 100
    lr: float = 1e-3
    max_train: int | None = None
    max_val: int | None = None
    max_test: int | None = None
    bf16: bool = False
    trunk: str = "layer3"
    head: str = "linear"
    precise_bn: int = 0
    bin_decode: str = "soft"


def protocol_dict(protocol: BenchProtocol | JsonDict) -> JsonDict:
    """A protocol as a dict with every field, for comparing against saved ones.

    Folders and checkpoints written before a field existed lack it; they get its default,
    which is what they were run with.
    """
    defaults = asdict(BenchProtocol(""))
    given = asdict(protocol) if isinstance(protocol, BenchProtocol) else dict(protocol)
    return {**defaults, **given}


def recompute_batchnorm_stats(
    model: torch.nn.Module, images: torch.Tensor, batch_size: int, device: torch.device, bf16: bool
) -> None:
    """Replace every batch-norm layer's running statistics by their average over ``images``.

    "Precise BN": the running averages (momentum 0.1) lag weights that still move fast;
    statistics recomputed with the current weights make eval mode match them. The
    weights are untouched; the model is left in eval mode.

    Args:
        model: a torch module.
        images: (N, 3, S, S) uint8 RGB images (the network input is pixel / 256).
        batch_size: images per forward pass.
        device: the model's torch device.
        bf16: bfloat16 autocast, as in training.
    """
    import torch

    bns = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    momenta = [bn.momentum for bn in bns]
    for bn in bns:
        bn.reset_running_stats()
        bn.momentum = None  # cumulative average over the batches below
    model.train()
    try:
        with torch.no_grad():
            for i in range(0, len(images), batch_size):
                x = _to_input(images[i : i + batch_size], device)
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                    model(x)
    finally:
        for bn, m in zip(bns, momenta, strict=True):
            bn.momentum = m
        model.eval()


PROFILES: dict[str, BenchProtocol] = {
    # The paper's protocol, for a machine with a GPU (not run here: no GPU was available).
    "paper": BenchProtocol("paper"),
    # A smaller protocol for 2 CPU cores (``--jobs 2``, one thread each): 64 x 64 input,
    # the first 4,000 training and 1,000 validation images and the whole test split of a
    # dataset generated with ``--size 64``, batch 64, 12 epochs, bf16 autocast (1.3-1.6x
    # faster on a CPU with AMX and the same accuracy in a 6-epoch check: mean e_RE 22.2°
    # against 23.1° in float32). Measured: all 23 configurations of the random set in
    # 68 min (docs/cube-benchmark.md).
    "cpu-small": BenchProtocol(
        "cpu-small",
        image_size=64,
        batch_size=64,
        epochs=12,
        max_train=4000,
        max_val=1000,
        bf16=True,
    ),
}


@dataclass
class BenchData:
    """A dataset loaded for training (all images in memory as uint8).

    Attributes:
        root: the dataset folder.
        name: the dataset name from its manifest (``random``, ``big-hole``, ...).
        images: split -> (N, 3, S, S) uint8 torch tensor, RGB.
        rotations: split -> (N, 3, 3) float64 numpy object -> world rotations.
        ids: split -> (N,) int64 ids (image file names).
        test_distance_deg: (N_test,) float64 geodesic distance of each test rotation to
            the nearest rotation of the training images used.
    """

    root: Path
    name: str
    images: dict[str, torch.Tensor]
    rotations: dict[str, np.ndarray]
    ids: dict[str, np.ndarray]
    test_distance_deg: np.ndarray

    @property
    def zeta_deg(self) -> float:
        """ζ of the data actually used (median test distance to the used training set)."""
        return float(np.median(self.test_distance_deg))


def load_bench_data(root: str | Path, protocol: BenchProtocol, progress: bool = True) -> BenchData:
    """Load a generated dataset's images and labels, resized to the protocol's input size.

    Args:
        root: a folder written by ``python -m synthetic generate``.
        protocol: gives the input size and the split limits.
        progress: show a progress bar.

    Returns:
        The :class:`BenchData`.

    Raises:
        BinposeError: missing or incomplete dataset, unreadable image.
    """
    import torch
    from tqdm import tqdm

    cv2 = import_cv2()
    root = Path(root)
    manifest = read_manifest(root)
    if manifest.get("status") != "complete":
        raise BinposeError(
            f"{root}: dataset generation is not complete (status {manifest.get('status')!r}); "
            "re-run the same `python -m synthetic generate` command to finish it"
        )
    limits = {"train": protocol.max_train, "val": protocol.max_val, "test": protocol.max_test}
    images, rotations, ids = {}, {}, {}
    s = protocol.image_size
    for split in ("train", "val", "test"):
        split_ids, R = read_labels(root / f"{split}.csv")
        limit = limits[split]
        n = len(split_ids) if limit is None else min(len(split_ids), limit)
        split_ids, R = split_ids[:n], R[:n]
        arr = np.empty((n, s, s, 3), dtype=np.uint8)
        for k, i in enumerate(tqdm(split_ids, desc=f"load {split}", disable=not progress)):
            path = image_path(root, split, i)
            img = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if img is None:
                raise BinposeError(f"{path}: missing or not a readable image")
            if img.shape[:2] != (s, s):
                img = cv2.resize(img, (s, s), interpolation=cv2.INTER_AREA)
            arr[k] = img[..., ::-1]
        images[split] = torch.from_numpy(arr).permute(0, 3, 1, 2).contiguous()
        rotations[split], ids[split] = R, split_ids
    dist, _ = nearest_rotation_deg(rotations["test"], rotations["train"])
    return BenchData(root, str(manifest["settings"]["dataset"]), images, rotations, ids, dist)


def _to_input(batch_uint8: torch.Tensor, device: torch.device) -> torch.Tensor:
    """(N, 3, S, S) uint8 -> float32 network input pixel / 256 on ``device``.

    Channels-last layout: oneDNN's (CPU) and cuDNN's fastest convolutions use it; on the
    reference CPU it made a training step 1.3x (float32) to 2.3x (with bf16) faster.
    """
    import torch

    x = batch_uint8.to(device, non_blocking=True).float().div_(256.0)
    return x.contiguous(memory_format=torch.channels_last)


def _step_settings(device: torch.device, bf16: bool) -> StepSettings:
    """The cube benchmark's steps: a non-finite loss skips the step (see training.core)."""
    from binpose.training.core import StepSettings

    return StepSettings(device=str(device), precision="bf16" if bf16 else "fp32", nan_policy="skip")


def _image_batches(
    images: torch.Tensor,
    device: torch.device,
    batch_size: int,
    order: torch.Tensor | None = None,
    rotations: torch.Tensor | None = None,
) -> Iterator[dict[str, torch.Tensor]]:
    """Batches ``{"input" (B, 3, S, S) float32 on device[, "R" (B, 3, 3)]}`` of uint8 images,
    in ``order`` (a permutation of the indices) or in index order."""
    n = len(images)
    for start in range(0, n, batch_size):
        idx = (
            order[start : start + batch_size]
            if order is not None
            else slice(start, start + batch_size)
        )
        batch = {"input": _to_input(images[idx], device)}
        if rotations is not None:
            batch["R"] = rotations[idx].to(device)
        yield batch


def _predict(model, images, cfg, batch_size: int, device, bf16: bool) -> np.ndarray:
    """Decoded rotations (N, 3, 3) float64 for uint8 images (N, 3, S, S), eval mode."""
    from binpose.training.core import eval_batches

    batches = _image_batches(images, device, batch_size)
    out = [
        cfg.representation.decode(o["rotation"].float()).double().cpu().numpy()
        for _, o in eval_batches(model, batches, _step_settings(device, bf16))
    ]
    return np.concatenate(out) if out else np.zeros((0, 3, 3))


def _result_path(run_dir: Path) -> Path:
    return run_dir / "result.json"


def _start(
    cfg: RotationConfig,
    protocol: BenchProtocol,
    seed: int,
    device: torch.device,
    weights_path: str | Path | None,
) -> tuple[torch.nn.Module, torch.optim.Optimizer, torch.Generator]:
    """The model (the seed's initial weights), its Adam and the batch-order generator.

    For one seed every configuration starts from the same trunk weights and sees the same
    batch order (the module docstring's fair comparison).
    """
    import torch

    torch.manual_seed(seed)
    model = build_model(
        cfg,
        3,
        trunk=protocol.trunk,
        head=protocol.head,
        translation=False,
        weights_path=weights_path,
    ).to(device, memory_format=torch.channels_last)  # type: ignore[call-overload]  # torch's stub
    opt = torch.optim.Adam(model.parameters(), lr=protocol.lr)
    return model, opt, torch.Generator().manual_seed(seed)


def _resume(
    path: Path, device: torch.device, protocol: BenchProtocol, seed: int
) -> tuple[dict[str, torch.Tensor], ResumeState] | None:
    """The weights and state of an interrupted run of this protocol and seed, or None
    (no ``last.pt``, an unreadable one, or one of another protocol or seed: start over;
    :func:`binpose.training.core.resume_run`, the resume of ``binpose train`` too)."""
    from binpose.training.core import resume_run

    def changes(stored: JsonDict) -> list[str]:
        meta = stored.get("meta") or {}
        same = protocol_dict(meta.get("protocol", {})) == protocol_dict(protocol)
        return [] if same and meta.get("seed") == seed else ["another protocol or seed"]

    resumed = resume_run(path, changes, on_change="restart", map_location=device)
    return None if resumed is None else (resumed.weights, resumed.state)


def _start_or_resume(
    cfg: RotationConfig,
    protocol: BenchProtocol,
    seed: int,
    device: torch.device,
    weights_path: str | Path | None,
    ckpt: Path,
) -> tuple[torch.nn.Module, torch.optim.Optimizer, torch.Generator, list[JsonDict], int, float]:
    """The network, optimiser and shuffling generator of a run (:func:`_start`), then
    an interrupted run's state restored from ``ckpt`` when it is this protocol's and
    seed's; with the history, the completed epochs and the training seconds so far."""
    model, opt, gen = _start(cfg, protocol, seed, device, weights_path)
    resumed = _resume(ckpt, device, protocol, seed)
    if resumed is None:
        return model, opt, gen, [], 0, 0.0
    weights, state = resumed  # continue an interrupted configuration
    model.load_state_dict(weights)
    opt.load_state_dict(state.optimizer_state)
    gen.set_state(state.rng_state["generator"])
    seconds = float(state.extra.get("train_seconds", 0.0))
    return model, opt, gen, state.history, state.epoch, seconds


def _validate(
    model: torch.nn.Module,
    data: BenchData,
    cfg: RotationConfig,
    protocol: BenchProtocol,
    device: torch.device,
) -> np.ndarray:
    """(N,) e_RE in degrees on the validation images after an epoch (the BatchNorm
    statistics recomputed first when the protocol asks for it)."""

    if protocol.precise_bn > 0:
        bn_images = data.images["train"][: protocol.precise_bn]
        recompute_batchnorm_stats(model, bn_images, protocol.batch_size, device, protocol.bf16)
    val_pred = _predict(model, data.images["val"], cfg, 256, device, protocol.bf16)
    return np.asarray(rotation_error_deg(val_pred, data.rotations["val"]), dtype=np.float64)


def _completed_result(path: Path) -> JsonDict | None:
    """The ``result.json`` of a configuration that finished, or None."""
    if not path.is_file():
        return None
    result: JsonDict = json.loads(path.read_text(encoding="utf-8"))
    return result if result.get("complete") else None


def _rotation_loss(
    cfg: RotationConfig,
) -> LossFn:
    """The training loss of the cube benchmark: ``cfg``'s rotation loss against the
    batch's rotations ``b["R"]`` (no translation, no other terms)."""

    def loss_fn(
        out: dict[str, torch.Tensor], b: dict[str, Any]
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        return cfg.loss(out["rotation"].float(), b["R"]), {}

    return loss_fn


def train_config(
    cfg: RotationConfig,
    data: BenchData,
    protocol: BenchProtocol,
    run_dir: str | Path,
    seed: int = 0,
    device: str = "cpu",
    weights_path: str | Path | None = None,
    progress: bool = True,
    epoch_budget: int | None = None,
) -> JsonDict | None:
    """Train one configuration, evaluate it on the test set, write its results.

    Writes into ``run_dir``: ``history.csv`` (per epoch: train loss, train and validation
    mean/median e_RE in degrees, skipped steps, seconds), ``test_predictions.csv`` (per
    test image: id, e_RE °, distance to the training set °, the predicted matrix
    row-major) and ``result.json`` (the metrics of :func:`binpose.metrics.
    summarize_rotation_errors`, protocol, seed, timing). A completed run is skipped.

    Args:
        cfg: a ``binpose.rotations.RotationConfig``.
        data: the loaded dataset.
        protocol: the training protocol.
        run_dir: the configuration's folder.
        seed: the seed (initial weights and batch order).
        device: ``cpu`` or ``cuda`` (or ``cuda:N``).
        weights_path: optional torchvision ImageNet ``resnet18`` state-dict (the paper used
            ImageNet weights; without it the trunk starts from random weights).
        progress: show a progress bar.
        epoch_budget: train at most this many epochs in this call and return None if the
            protocol's epochs are not reached yet (a later call continues from
            ``last.pt``); None trains to the end.

    Returns:
        The contents of ``result.json``, or None when ``epoch_budget`` stopped it early.
    """
    import torch

    from binpose.training.core import ResumeState, save_train_state, train_epoch_core

    run_dir = Path(run_dir)
    done = _result_path(run_dir)
    finished = _completed_result(done)
    if finished is not None:
        return finished
    run_dir.mkdir(parents=True, exist_ok=True)
    cfg = get_config(cfg).with_bin_decode(protocol.bin_decode)
    dev = torch.device(device)
    identity = {"protocol": asdict(protocol), "seed": seed}
    ckpt = run_dir / "last.pt"
    model, opt, gen, history, start_epoch, train_seconds = _start_or_resume(
        cfg, protocol, seed, dev, weights_path, ckpt
    )

    images, R_train = data.images["train"], torch.as_tensor(data.rotations["train"]).float()
    n = len(images)
    steps = math.ceil(n / protocol.batch_size)
    stop = (
        protocol.epochs
        if epoch_budget is None
        else min(protocol.epochs, start_epoch + epoch_budget)
    )

    for epoch in range(start_epoch, stop):
        t0 = time.perf_counter()
        perm = torch.randperm(n, generator=gen)
        sums = train_epoch_core(
            model,
            _image_batches(images, dev, protocol.batch_size, perm, R_train),
            opt,
            _rotation_loss(cfg),
            _step_settings(dev, protocol.bf16),
            config=cfg,
            symmetry=NO_SYMMETRY,
            total=steps,
            desc=f"{cfg.id:>2} {cfg.name} epoch {epoch + 1}/{protocol.epochs}",
            progress=progress,
        )
        train_seconds += time.perf_counter() - t0
        val_err = _validate(model, data, cfg, protocol, dev)
        history.append(_history_row(epoch + 1, sums, val_err, time.perf_counter() - t0))
        state = ResumeState(
            epoch=epoch + 1,
            history=history,
            optimizer_state=opt.state_dict(),
            rng_state={"generator": gen.get_state()},
            extra={"train_seconds": train_seconds},
        )
        save_train_state(ckpt, model, state, identity)

    if stop < protocol.epochs:
        return None
    result = _test_and_write(model, cfg, data, protocol, run_dir, history, dev)
    result |= {"seed": seed, "pretrained": weights_path is not None}
    result["train_seconds"] = round(train_seconds, 2)
    atomic_write_text(done, json.dumps(result, indent=2) + "\n")
    ckpt.unlink(missing_ok=True)
    return result


def _test_and_write(
    model: torch.nn.Module,
    cfg: RotationConfig,
    data: BenchData,
    protocol: BenchProtocol,
    run_dir: Path,
    history: list[dict[str, float]],
    dev: torch.device,
) -> JsonDict:
    """A trained configuration on the test set: ``history.csv`` and
    ``test_predictions.csv`` written, and the body of its ``result.json`` (without the
    seed, the weights' origin and the training time, which the caller knows)."""

    t0 = time.perf_counter()
    pred = _predict(model, data.images["test"], cfg, 256, dev, protocol.bf16)
    errors = rotation_error_deg(pred, data.rotations["test"])
    test_seconds = time.perf_counter() - t0
    _write_history(run_dir / "history.csv", history)
    _write_predictions(run_dir / "test_predictions.csv", data, errors, pred)
    return {
        "complete": True,
        "config": _config_summary(cfg),
        "dataset": data.name,
        "data": str(data.root),
        "sizes": {k: len(v) for k, v in data.rotations.items()},
        "zeta_deg": data.zeta_deg,
        "protocol": asdict(protocol),
        "device": str(dev),
        "metrics": summarize_rotation_errors(errors),
        "final_val_mean_deg": history[-1]["val_mean_deg"] if history else None,
        "skipped_steps": int(sum(h["skipped_steps"] for h in history)),
        "test_seconds": round(test_seconds, 2),
    }


def _config_summary(cfg: RotationConfig) -> dict[str, int | str]:
    """The configuration block of ``result.json``."""
    return {
        "id": cfg.id,
        "name": cfg.name,
        "representation": cfg.representation.name,
        "representation_label": cfg.representation.label,
        "loss": cfg.loss_label,
    }


def _history_row(
    epoch: int, sums: EpochSums, val_err: np.ndarray, seconds: float
) -> dict[str, float]:
    """One row of ``history.csv``: training loss and errors (degrees), validation errors
    (degrees), skipped steps, seconds."""
    tr = sums.rot_errors_deg if sums.n else np.array([np.nan])
    return {
        "epoch": epoch,
        "train_loss": sums.loss / sums.n if sums.n else float("nan"),
        "train_mean_deg": float(np.mean(tr)),
        "train_median_deg": float(np.median(tr)),
        "val_mean_deg": float(np.mean(val_err)),
        "val_median_deg": float(np.median(val_err)),
        "skipped_steps": sums.skipped,
        "seconds": seconds,
    }


def _write_history(path: Path, history: list[dict[str, float]]) -> None:
    cols = [
        "epoch",
        "train_loss",
        "train_mean_deg",
        "train_median_deg",
        "val_mean_deg",
        "val_median_deg",
        "skipped_steps",
        "seconds",
    ]
    with atomic_write(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for row in history:
            w.writerow({k: row[k] for k in cols})


def _write_predictions(path: Path, data: BenchData, errors: np.ndarray, pred: np.ndarray) -> None:
    with atomic_write(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "id",
                "error_deg",
                "distance_to_train_deg",
                *(f"p{r}{c}" for r in "123" for c in "123"),
            ]
        )
        for i, e, d, P in zip(data.ids["test"], errors, data.test_distance_deg, pred, strict=True):
            w.writerow([int(i), f"{e:.6f}", f"{d:.6f}", *(f"{x:.9f}" for x in P.ravel())])


def read_history(run_dir: str | Path) -> list[dict[str, float]]:
    """The per-epoch history of a finished run (``history.csv``)."""
    with open(Path(run_dir) / "history.csv", newline="", encoding="utf-8") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def read_predictions(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(errors °, distances to the training set °) of a finished run's test images."""
    with open(Path(run_dir) / "test_predictions.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return (
        np.array([float(r["error_deg"]) for r in rows]),
        np.array([float(r["distance_to_train_deg"]) for r in rows]),
    )


def with_overrides(protocol: BenchProtocol, **overrides: Any) -> BenchProtocol:
    """``protocol`` with the non-None ``overrides`` applied (CLI flags)."""
    return replace(protocol, **{k: v for k, v in overrides.items() if v is not None})
