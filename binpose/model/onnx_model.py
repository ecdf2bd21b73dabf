"""The pose network exported to ONNX (``binpose export CK --onnx OUT.onnx``), run by onnxruntime.

An exported ``.onnx`` file is self-describing like a checkpoint: the network (input
``"input"`` (N, C, H, W) float32 with a dynamic batch axis; outputs named as the keys of
:meth:`binpose.model.network.PoseNet.forward`: ``"rotation"`` (N, dim) raw head output and,
with a translation head, ``"translation"`` (N, 3) mm, camera frame) and, in the model's
``metadata_props``, everything :class:`binpose.predictor.Predictor` needs (all values are
strings; JSON where noted)::

    binpose.format         "binpose-onnx/1"
    binpose.version        the binpose version that exported it
    binpose.config         JSON {"id", "name", "representation", "loss_label", "dim", "bin_decode"}
    binpose.input_spec     JSON InputSpec.to_dict(), as the checkpoint stores it
    binpose.symmetry       JSON SymmetryGroup.to_dict()
    binpose.model_kwargs   JSON {"in_channels", "trunk", "head", "translation"}
    binpose.fingerprint    the source checkpoint's weights fingerprint
    binpose.metrics        JSON (NaN allowed)
    binpose.meta           JSON (NaN allowed)
    binpose.export         JSON {"source", "created", "torch", "onnx_opset", "check"}
    binpose.graph_sha256   short sha256 of the serialised graph (checked on load)

:func:`load_onnx_checkpoint` reads such a file into an :class:`OnnxCheckpoint`: a
:class:`binpose.checkpoint.Checkpoint` whose descriptive parts (``config``,
``input_spec``, ``symmetry``, ``model_kwargs``, ``metrics``, ``meta``, ``fingerprint``,
``path``) are validated exactly as a ``.pt`` file's are, and whose :meth:`build_model`
returns an :class:`OnnxNetwork`: called like the torch network, run by an onnxruntime
``InferenceSession`` on the CPU. ``Predictor.from_checkpoint`` dispatches on the file's
suffix (:func:`is_onnx_path`), so an ``.onnx`` is taken wherever a checkpoint is.

Exporting is :mod:`binpose.model.onnx_export`'s job (:func:`~binpose.model.onnx_export.
export_onnx`); this module only reads and runs. Importing it imports neither onnx nor
onnxruntime (they load on first use).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from binpose.checkpoint import Checkpoint
from binpose.errors import BinposeError, CheckpointError
from binpose.jsontypes import JsonDict

if TYPE_CHECKING:
    import torch
    from onnx import ModelProto
    from torch.optim.optimizer import StateDict

__all__ = [
    "FORMAT",
    "INPUT_NAME",
    "METADATA_KEYS",
    "OnnxCheckpoint",
    "OnnxNetwork",
    "graph_fingerprint",
    "is_onnx_path",
    "load_onnx_checkpoint",
    "parse_onnx_checkpoint",
]

FORMAT = "binpose-onnx/1"
"""The format marker in ``metadata_props["binpose.format"]``."""

_FORMAT_PREFIX, _, _FORMAT_VERSION = FORMAT.rpartition("/")

INPUT_NAME = "input"
"""The network input's name in the exported graph."""

PREFIX = "binpose."

METADATA_KEYS = (
    "format",
    "version",
    "config",
    "input_spec",
    "symmetry",
    "model_kwargs",
    "fingerprint",
    "metrics",
    "meta",
    "export",
    "graph_sha256",
)
"""The keys (after the ``binpose.`` prefix) an exported model's metadata holds."""

_JSON_KEYS = ("config", "input_spec", "symmetry", "model_kwargs", "metrics", "meta", "export")


def is_onnx_path(path: str | Path) -> bool:
    """Whether ``path`` names an ONNX model (by its suffix, ``.onnx`` in any case)."""
    return Path(path).suffix.lower() == ".onnx"


def graph_fingerprint(model_proto: ModelProto) -> str:
    """Short (16 hex digits) sha256 of an ``onnx.ModelProto``'s serialised graph."""
    data = model_proto.graph.SerializeToString(deterministic=True)
    return hashlib.sha256(data).hexdigest()[:16]


class OnnxNetwork:
    """The exported network, called like :class:`binpose.model.network.PoseNet`.

    One onnxruntime ``InferenceSession`` (CPUExecutionProvider); ``session.run`` is
    thread-safe, so one OnnxNetwork serves a thread pool (the Predictor's contract).

    Args:
        model: the serialised ONNX model.
        name: the file it came from (for error messages).
        threads: intra-op threads of the session; None takes torch's current
            ``torch.get_num_threads()`` (what the service and ``one_torch_thread`` set).

    Raises:
        CheckpointError: onnxruntime cannot build a session from the model.
    """

    def __init__(self, model: bytes, name: str | Path, threads: int | None = None) -> None:
        import onnxruntime as ort
        import torch

        self.name = str(name)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads or torch.get_num_threads())
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.log_severity_level = 3  # errors only
        try:
            self.session = ort.InferenceSession(
                model, sess_options=opts, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime's Fail / InvalidGraph / NotImplemented
            detail = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
            raise CheckpointError(f"{name}: onnxruntime cannot load the model: {detail}") from exc
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise CheckpointError(f"{name}: expected one (N, C, H, W) input, got {inputs}")
        self.input_name = inputs[0].name
        self.input_shape: tuple[int | str | None, ...] = tuple(inputs[0].shape)
        self.output_names = [o.name for o in self.session.get_outputs()]
        self.threads = opts.intra_op_num_threads

    @property
    def has_translation(self) -> bool:
        return "translation" in self.output_names

    def eval(self) -> OnnxNetwork:
        """Itself (always in inference mode), as ``nn.Module.eval`` would."""
        return self

    def __call__(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Raw rotation output and translation in mm, as ``PoseNet.forward``.

        Args:
            x: (N, C, H, W) float network input (``binpose.data.prepare_input``), on the
                CPU; cast to float32.

        Returns:
            ``{"rotation": (N, dim) raw, "translation": (N, 3) mm, camera frame}``, float32
            CPU tensors; without a translation head the ``"translation"`` key is absent.

        Raises:
            ValueError: an input whose shape is not (N, C, H, W) of the exported model.
        """
        import torch

        c, h, w = self.input_shape[1:]
        if x.ndim != 4 or tuple(x.shape[1:]) != (c, h, w):
            raise ValueError(f"expected input (N, {c}, {h}, {w}), got {tuple(x.shape)}")
        feed = {self.input_name: x.detach().to("cpu", torch.float32).contiguous().numpy()}
        outputs = self.session.run(self.output_names, feed)
        return {n: torch.from_numpy(v) for n, v in zip(self.output_names, outputs, strict=True)}

    forward = __call__

    def __repr__(self) -> str:
        return f"<OnnxNetwork {self.name} input {self.input_shape}, {self.threads} thread(s)>"


@dataclass
class OnnxCheckpoint(Checkpoint):
    """An exported ``.onnx`` model, loaded: a :class:`Checkpoint` without torch weights.

    ``config``, ``input_spec``, ``symmetry``, ``model_kwargs``, ``metrics``, ``meta`` and
    ``fingerprint`` (the source checkpoint's) come from the model's metadata and are
    checked as a ``.pt`` file's; :meth:`build_model` runs the graph with onnxruntime.

    Attributes:
        path: the ``.onnx`` file.
        data: the decoded metadata, laid out as a checkpoint's (no ``weights``).
        model_bytes: the serialised model (sessions are built from it).
        export: the export record (``binpose.export``: source, created, torch, opset,
            the torch-vs-onnxruntime check).
        binpose_version: the binpose version that exported it.
    """

    model_bytes: bytes = field(default=b"", repr=False)
    export: JsonDict = field(default_factory=dict)
    binpose_version: str = ""

    @property
    def state_dict(self) -> dict[str, torch.Tensor]:
        raise CheckpointError(
            f"{self.path}: an exported ONNX model holds no torch weights (use the .pt it was "
            "exported from)"
        )

    @property
    def optimizer_state(self) -> StateDict | None:
        return None

    @property
    def epoch(self) -> int | None:
        return None

    @property
    def rng_state(self) -> dict[str, Any] | None:
        return None

    def build_model(self, device: str = "cpu") -> OnnxNetwork:  # type: ignore[override]
        """The network as an onnxruntime session on the CPU (see :class:`OnnxNetwork`).

        Raises:
            BinposeError: a device other than the CPU (onnxruntime runs this model there).
            CheckpointError: onnxruntime cannot load the model.
        """
        if str(device).split(":")[0] != "cpu":
            raise BinposeError(
                f"{self.path}: an ONNX model runs on the CPU (onnxruntime's CPU provider), "
                f"not on {device!r}; pass --device cpu or use the .pt checkpoint"
            )
        return OnnxNetwork(self.model_bytes, self.path)


def _metadata(proto: ModelProto) -> dict[str, str]:
    return {p.key[len(PREFIX) :]: p.value for p in proto.metadata_props if p.key.startswith(PREFIX)}


def parse_onnx_checkpoint(data: bytes, path: str | Path) -> OnnxCheckpoint:
    """An :class:`OnnxCheckpoint` from a serialised model (what :func:`load_onnx_checkpoint`
    reads; ``binpose export`` checks its output with it before writing).

    Args:
        data: the ``.onnx`` file's bytes.
        path: the file they are (or will be) in, for ``path`` and error messages.

    Raises:
        CheckpointError: naming ``path``: empty, truncated or corrupt data, a model not
            written by ``binpose export``, a newer format, or bad metadata.
    """
    import onnx
    from google.protobuf.message import DecodeError

    path = Path(path)
    if not data:
        raise CheckpointError(f"{path}: empty file (expected an ONNX model from binpose export)")
    try:
        proto = onnx.load_model_from_string(data)
    except (DecodeError, ValueError, RuntimeError) as exc:
        detail = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        raise CheckpointError(
            f"{path}: cannot read the ONNX model (truncated, corrupt or not ONNX): {detail}"
        ) from exc
    meta = _metadata(proto)
    marker = meta.get("format")
    if marker is None:
        raise CheckpointError(
            f"{path}: not a binpose ONNX model (no '{PREFIX}format' metadata): a foreign or "
            f"truncated file; export a checkpoint with `binpose export CK --onnx {path.name}`"
        )
    prefix, _, version = marker.rpartition("/")
    if prefix != _FORMAT_PREFIX or not version.isdigit():
        raise CheckpointError(f"{path}: unknown model format {marker!r} (expected {FORMAT!r})")
    if int(version) > int(_FORMAT_VERSION):
        raise CheckpointError(
            f"{path}: ONNX model format {marker!r} is newer than this binpose reads "
            f"({FORMAT!r}); upgrade binpose"
        )
    missing = [PREFIX + k for k in METADATA_KEYS if k not in meta]
    if missing:
        raise CheckpointError(
            f"{path}: binpose metadata incomplete (missing {', '.join(missing)}): the file is "
            "truncated or corrupt"
        )
    actual = graph_fingerprint(proto)
    if actual != meta["graph_sha256"]:
        raise CheckpointError(
            f"{path}: graph fingerprint {actual} does not match the stored "
            f"{meta['graph_sha256']} (the file is corrupt)"
        )
    decoded: JsonDict = {}
    for key in _JSON_KEYS:
        try:
            decoded[key] = json.loads(meta[key])
        except ValueError as exc:
            raise CheckpointError(f"{path}: metadata {PREFIX}{key} is not JSON ({exc})") from exc
        if not isinstance(decoded[key], dict):
            raise CheckpointError(f"{path}: metadata {PREFIX}{key} is not a JSON object")
    layout = {k: decoded[k] for k in _JSON_KEYS if k != "export"}
    ckpt = OnnxCheckpoint(
        path=path,
        data={**layout, "weights_sha256": meta["fingerprint"]},
        model_bytes=data,
        export=decoded["export"],
        binpose_version=meta["version"],
    )
    for check in ("config", "input_spec", "symmetry"):  # the .pt file's checks, now
        getattr(ckpt, check)
    return ckpt


def load_onnx_checkpoint(path: str | Path) -> OnnxCheckpoint:
    """Read and validate an ``.onnx`` file written by ``binpose export``.

    Args:
        path: the ``.onnx`` file.

    Returns:
        The :class:`OnnxCheckpoint` (no session built yet: :meth:`~OnnxCheckpoint.build_model`).

    Raises:
        CheckpointError: naming the file when it is missing, empty, truncated, corrupt, not
            written by ``binpose export``, or of a newer format.
    """
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such ONNX model file")
    if not path.is_file():
        raise CheckpointError(f"{path}: not a file (expected an .onnx model)")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    return parse_onnx_checkpoint(data, path)


# -- export --------------------------------------------------------------------------------
