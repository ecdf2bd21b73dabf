"""Self-describing checkpoints, saved and loaded without running pickled code.

In the core (not in :mod:`binpose.training`): training writes checkpoints, and inference
(:class:`binpose.predictor.Predictor`, the service, the viewer) reads them without
importing anything of training.

A checkpoint is one ``torch.save`` file holding only tensors and JSON-able containers
(dict, list, str, int, float, bool, None), so :func:`load_checkpoint` reads it with
``torch.load(weights_only=True)``: a foreign or malicious file cannot execute code. It
carries everything needed to use it alone: the weights, the rotation config (id + name:
representation and loss), the ``build_model`` arguments, the input spec (size, channels,
normalisation statistics), the symmetry group, metrics, and ``meta`` (training args, data
fingerprint, code version, creation time). Resumable checkpoints (``last.pt``) add the
optimiser state, the epoch and the RNG states.

Layout of the file (format version 1)::

    {"format": "binpose-checkpoint", "format_version": 1,
     "weights": {name: tensor}, "weights_sha256": str,
     "config": {"id", "name", "representation", "loss_label", "dim", "bin_decode"},
     "model_kwargs": {"in_channels", "trunk", "head", "translation"},
     "input_spec": InputSpec.to_dict(), "symmetry": SymmetryGroup.to_dict(),
     "metrics": {...}, "meta": {...},
     "optimizer": optimizer.state_dict() | None, "epoch": int | None, "rng_state": {...} | None}
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from binpose.errors import CheckpointError
from binpose.io_utils import atomic_path
from binpose.jsontypes import JsonDict
from binpose.rotations import get_config
from binpose.symmetry import SymmetryGroup

if TYPE_CHECKING:
    import torch
    from torch.optim.optimizer import StateDict

    from binpose.data.spec import InputSpec
    from binpose.model.network import PoseNet
    from binpose.rotations.configs import RotationConfig

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "Checkpoint",
    "code_version",
    "load_checkpoint",
    "save_checkpoint",
    "to_jsonable",
    "unwrap_model",
    "weights_fingerprint",
]

FORMAT = "binpose-checkpoint"
FORMAT_VERSION = 1
_REQUIRED = (
    "weights",
    "weights_sha256",
    "config",
    "model_kwargs",
    "input_spec",
    "symmetry",
    "metrics",
    "meta",
)


def unwrap_model(model: torch.nn.Module) -> torch.nn.Module:
    """The bare module inside DistributedDataParallel / DataParallel / torch.compile."""
    while True:
        if hasattr(model, "module"):
            model = model.module  # type: ignore[assignment]  # a wrapper holds a Module
        elif hasattr(model, "_orig_mod"):
            model = model._orig_mod  # type: ignore[assignment]
        else:
            return model


def weights_fingerprint(state_dict: Mapping[str, object]) -> str:
    """Short (16 hex digits) sha256 over the sorted names, dtypes, shapes and bytes."""
    import torch

    h = hashlib.sha256()
    for name in sorted(state_dict):
        t = state_dict[name]
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"weight {name!r} is a {type(t).__name__}, not a tensor")
        t = t.detach().cpu().contiguous()
        h.update(name.encode())
        h.update(str(t.dtype).encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()[:16]


def to_jsonable(obj: object) -> Any:
    """Convert numpy scalars/arrays, tuples and paths to plain JSON-able Python values.

    Tensors are kept (they are safe under ``weights_only``) only where a caller passes
    them inside ``rng_state``; metrics and meta must be JSON-able.

    Raises:
        TypeError: for an object with no JSON form.
    """
    import numpy as np

    # exact built-in types: a str/int subclass (e.g. torch.__version__) would be pickled
    # as its class, which weights_only loading refuses
    if obj is None or isinstance(obj, bool):
        return obj if obj is None else bool(obj)
    if isinstance(obj, str):
        return str(obj)
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    raise TypeError(f"{type(obj).__name__} has no JSON form: {obj!r}"[:200])


_GIT_COMMIT: list[str | bool | None] = []  # [commit sha | None, dirty | None], filled once


def code_version() -> dict[str, str | bool | None]:
    """``{"binpose": __version__, "git_commit": sha | None, "git_dirty": bool | None}``."""
    from binpose import __version__

    if not _GIT_COMMIT:
        repo = Path(__file__).resolve().parents[2]
        commit = dirty = None
        try:
            r = subprocess.run(
                ["git", "-C", str(repo), "rev-parse", "HEAD"],
                capture_output=True,
                text=True,
                timeout=5,
            )
            if r.returncode == 0:
                commit = r.stdout.strip()
                s = subprocess.run(
                    ["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                    capture_output=True,
                    text=True,
                    timeout=5,
                )
                dirty = bool(s.stdout.strip()) if s.returncode == 0 else None
        except (OSError, subprocess.SubprocessError):
            pass
        _GIT_COMMIT.extend([commit, dirty])
    return {"binpose": __version__, "git_commit": _GIT_COMMIT[0], "git_dirty": _GIT_COMMIT[1]}


def _config_to_dict(config: RotationConfig) -> dict[str, int | str]:
    try:
        rep = config.representation
        return {
            "id": int(config.id),
            "name": str(config.name),
            "representation": str(rep.name),
            "loss_label": str(config.loss_label),
            "dim": int(rep.dim),
            "bin_decode": str(getattr(config, "bin_decode", "soft")),
        }
    except AttributeError as exc:
        raise ValueError(
            f"config must be a binpose.rotations.RotationConfig, got {type(config).__name__}"
        ) from exc


def save_checkpoint(
    path: str | Path,
    model: torch.nn.Module,
    *,
    config: RotationConfig,
    input_spec: InputSpec | JsonDict,
    symmetry: SymmetryGroup | Mapping[str, object],
    metrics: JsonDict,
    meta: JsonDict,
    optimizer: torch.optim.Optimizer | None = None,
    epoch: int | None = None,
    rng_state: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint atomically (a reader never sees a half-written file).

    Args:
        path: target file (``best.pt``, ``last.pt``, ...); parent folders are created.
        model: the PoseNet from ``build_model`` (a DDP / compiled wrapper is unwrapped);
            its ``model_kwargs`` attribute is stored for ``build_model``.
        config: the ``RotationConfig`` it was trained with.
        input_spec: the ``binpose.data.InputSpec`` (or its ``to_dict()``).
        symmetry: the ``binpose.symmetry.SymmetryGroup`` (or its ``to_dict()``).
        metrics: JSON-able dict (best validation metrics, epoch, history ...).
        meta: JSON-able dict (training args, data fingerprint ...); ``created`` (UTC ISO
            time) and ``code_version`` are filled in when absent.
        optimizer: optional optimiser whose ``state_dict()`` is stored (resume).
        epoch: optional number of completed epochs (resume).
        rng_state: optional dict of tensors / JSON-able values (resume).

    Returns:
        The path written.

    Raises:
        ValueError: when an argument is of the wrong kind or not JSON-able.
    """
    import torch

    net = unwrap_model(model)
    kwargs = getattr(net, "model_kwargs", None)
    if not isinstance(kwargs, dict):
        raise ValueError(
            f"model must come from binpose.model.build_model (no model_kwargs on "
            f"{type(net).__name__})"
        )
    weights = {k: v.detach().cpu().clone().contiguous() for k, v in net.state_dict().items()}
    spec_d = input_spec.to_dict() if hasattr(input_spec, "to_dict") else dict(input_spec)
    sym_d = symmetry.to_dict() if hasattr(symmetry, "to_dict") else dict(symmetry)
    meta = dict(meta)
    meta.setdefault("created", _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
    meta.setdefault("code_version", code_version())
    try:
        payload: dict[str, object] = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "weights": weights,
            "weights_sha256": weights_fingerprint(weights),
            "config": _config_to_dict(config),
            "model_kwargs": to_jsonable(kwargs),
            "input_spec": to_jsonable(spec_d),
            "symmetry": to_jsonable(sym_d),
            "metrics": to_jsonable(metrics),
            "meta": to_jsonable(meta),
            "optimizer": None if optimizer is None else optimizer.state_dict(),
            "epoch": None if epoch is None else int(epoch),
            "rng_state": rng_state,
        }
        # Prove JSON-ability of the descriptive parts (weights_only can load them).
        json.dumps({k: payload[k] for k in ("config", "model_kwargs", "input_spec", "symmetry")})
        json.dumps({"metrics": payload["metrics"], "meta": payload["meta"]}, allow_nan=True)
    except TypeError as exc:
        raise ValueError(f"checkpoint content is not JSON-able: {exc}") from exc
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
        try:  # never leave a checkpoint that the safe loader would refuse
            torch.load(tmp, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise ValueError(
                f"checkpoint content is not loadable with weights_only=True: "
                f"{_load_error_detail(exc)}"
            ) from exc
    return Path(path)


@dataclass
class Checkpoint:
    """A loaded checkpoint. Build the network with :meth:`build_model`.

    Attributes:
        path: the file it was read from.
        data: the raw dict (see the module docstring for the layout).
    """

    path: Path
    data: dict[str, Any] = field(repr=False)

    # -- descriptive parts --------------------------------------------------------------
    @property
    def config_dict(self) -> JsonDict:
        """``{"id", "name", "representation", "loss_label", "dim", "bin_decode"}`` as stored
        (``bin_decode`` absent in checkpoints written before it: ``soft``)."""
        return dict(self.data["config"])

    @property
    def config(self) -> RotationConfig:
        """The ``RotationConfig`` from ``binpose.rotations`` (looked up by name, checked)."""

        stored = self.data["config"]
        try:
            cfg = get_config(stored["name"])
        except (KeyError, ValueError) as exc:
            raise CheckpointError(
                f"{self.path}: rotation config {stored.get('name')!r} (id {stored.get('id')}) "
                f"is unknown to this binpose version: {exc}"
            ) from exc
        if int(cfg.id) != int(stored["id"]) or int(cfg.representation.dim) != int(stored["dim"]):
            raise CheckpointError(
                f"{self.path}: rotation config {stored['name']!r} was id {stored['id']} "
                f"with {stored['dim']} outputs; this binpose has id {cfg.id} with "
                f"{cfg.representation.dim}"
            )
        try:  # checkpoints before --bin-decode decoded soft
            return cfg.with_bin_decode(str(stored.get("bin_decode", "soft")))
        except ValueError as exc:
            name = stored["name"]
            raise CheckpointError(f"{self.path}: rotation config {name!r}: {exc}") from exc

    @property
    def input_spec(self) -> InputSpec:
        """The ``binpose.data.InputSpec`` (size, channels, normalisation statistics)."""
        from binpose.data import InputSpec

        try:
            return InputSpec.from_dict(self.data["input_spec"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{self.path}: bad input spec ({exc})") from exc

    @property
    def symmetry(self) -> SymmetryGroup:
        """The ``binpose.symmetry.SymmetryGroup`` used for labels and evaluation."""

        try:
            return SymmetryGroup.from_dict(self.data["symmetry"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{self.path}: bad symmetry group ({exc})") from exc

    @property
    def model_kwargs(self) -> JsonDict:
        """``build_model`` arguments: in_channels, trunk, head, translation."""
        return dict(self.data["model_kwargs"])

    @property
    def metrics(self) -> JsonDict:
        return self.data["metrics"]

    @property
    def meta(self) -> JsonDict:
        return self.data["meta"]

    @property
    def fingerprint(self) -> str:
        """Short sha256 of the weights (checked against the file's content on load)."""
        return str(self.data["weights_sha256"])

    # -- weights and training state --------------------------------------------------------
    @property
    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.data["weights"]

    @property
    def optimizer_state(self) -> StateDict | None:
        return self.data.get("optimizer")

    @property
    def epoch(self) -> int | None:
        return self.data.get("epoch")

    @property
    def rng_state(self) -> dict[str, Any] | None:
        return self.data.get("rng_state")

    def build_model(self, device: str = "cpu") -> PoseNet:
        """The network with these weights, in eval mode, on ``device`` (default CPU)."""
        # the builder module alone (not the binpose.model package, whose onnx_model imports
        # this module), imported here because it imports torch (about 1 s) and reading a
        # checkpoint's metadata (fingerprint, card, calibration lookup) must not
        from binpose.model.build import build_model

        model = build_model(self.config, **self.model_kwargs)
        try:
            model.load_state_dict(self.state_dict, strict=True)
        except RuntimeError as exc:
            raise CheckpointError(
                f"{self.path}: weights do not fit the stored model ({exc})"[:600]
            ) from exc
        return model.to(device).eval()


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read and validate a checkpoint without running pickled code.

    Args:
        path: a ``.pt`` file, or ``"pretrained"`` for the model shipped with binpose
            (:func:`binpose.pretrained.resolve_checkpoint`).

    Raises:
        CheckpointError: naming the file when it is missing, truncated, corrupt, not a
            binpose checkpoint, or written by a newer format version.
    """
    import torch

    from binpose.pretrained import resolve_checkpoint

    path = resolve_checkpoint(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint file")
    if not path.is_file():
        raise CheckpointError(f"{path}: not a file (expected a .pt checkpoint)")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # zip errors, EOF, UnpicklingError (unsafe or foreign pickles)
        detail = _load_error_detail(exc)
        raise CheckpointError(
            f"{path}: cannot read the checkpoint (truncated, corrupt or not a torch file): {detail}"
        ) from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a binpose checkpoint (no '{FORMAT}' header)")
    version = data.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {version!r} is newer than this binpose "
            f"reads ({FORMAT_VERSION}); upgrade binpose"
        )
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(missing)}")
    weights = data["weights"]
    if not isinstance(weights, dict) or not weights:
        raise CheckpointError(f"{path}: checkpoint holds no weights")
    try:
        actual = weights_fingerprint(weights)
    except TypeError as exc:
        raise CheckpointError(f"{path}: corrupt weights ({exc})") from exc
    if actual != data["weights_sha256"]:
        raise CheckpointError(
            f"{path}: weights fingerprint {actual} does not match the stored "
            f"{data['weights_sha256']} (the file is corrupt)"
        )
    for name in weights:
        t = weights[name]
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise CheckpointError(f"{path}: weight {name!r} holds NaN or inf")
    for key in ("config", "model_kwargs", "input_spec", "symmetry", "metrics", "meta"):
        if not isinstance(data[key], dict):
            raise CheckpointError(f"{path}: checkpoint field {key!r} is not a dict")
    return Checkpoint(path=path, data=data)


def _load_error_detail(exc: BaseException) -> str:
    """The informative line of a torch.load error (its first line is often boilerplate)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    for ln in lines:
        if "Unsupported global" in ln or "Unsupported operand" in ln:
            return ln[:200] + " (the file holds pickled objects; binpose never unpickles them)"
    return lines[0][:200] if lines else type(exc).__name__
