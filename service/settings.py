"""The service's settings: one typed object, read from ``BINPOSE_*`` environment variables.

Every field can be set as an environment variable with the prefix ``BINPOSE_`` (e.g.
``BINPOSE_CHECKPOINT=/models/model.pt``, ``BINPOSE_MAX_UPLOAD_BYTES=67108864``) or passed
to :class:`Settings` directly (``binpose serve`` does that for its options). pydantic
validates the values, so a bad setting fails at start-up with a message naming it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from binpose.bins.catalogue import AUTO, BinCatalogue
from binpose.errors import BinposeError
from binpose.frames import load_extrinsic
from binpose.pose import RefineMode
from binpose.scans.validity import WORKING_RANGE_MM, check_working_range

__all__ = ["DEFAULT_MAX_UPLOAD_BYTES", "ENV_PREFIX", "Settings"]

ENV_PREFIX = "BINPOSE_"
DEFAULT_MAX_UPLOAD_BYTES = 256 * 1024 * 1024
"""256 MiB: a full-resolution PhoXi scan (2064 x 1544 float32 XYZ EXR + PNG) is ~40 MiB."""


class Settings(BaseSettings):
    """Configuration of one service process (see the module docstring for the env names)."""

    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, extra="forbid")

    checkpoint: Path | None = Field(
        default=None,
        description="binpose checkpoint (.pt) to serve; None (or 'pretrained'): the pretrained "
        "model shipped with binpose",
    )
    device: str = Field(default="cpu", description="torch device for inference (cpu, cuda, cuda:1)")
    refine: RefineMode = Field(
        default="icp",
        description="default refinement of POST /predict (its ?refine= overrides): icp refines "
        "the network's pose and its hypotheses and keeps the best-verified one",
    )
    bin: str | None = Field(
        default=None,
        description="the catalogue bin POST /predict aligns and verifies (its ?bin= "
        "overrides; binpose bins list): a name, or auto (try every catalogue bin); None: "
        "the grey box",
    )
    extrinsic: Path | None = Field(
        default=None,
        description='camera -> robot-base transform file (JSON {"T_base_cam": 4x4, "units", '
        '"frame"} or 16 numbers in mm): answers also give the pose in that frame',
    )
    units: Literal["mm", "m"] = Field(
        default="mm", description="unit of the output frame's translation (m: ROS, REP 103)"
    )
    z_range_mm: tuple[float, float] = Field(
        default=WORKING_RANGE_MM,
        description="the scanner's working range on Z (mm) as JSON, e.g. [458, 2118]; points "
        "outside it, non-finite ones and ones at z <= 0 are dropped (counted in the answer)",
    )
    max_upload_bytes: int = Field(
        default=DEFAULT_MAX_UPLOAD_BYTES,
        ge=1,
        description="largest request body in bytes (413 beyond, counted while it streams)",
    )
    max_image_pixels: int = Field(
        default=4096 * 4096,
        ge=1,
        description="largest scan (width x height) accepted; larger uploads get 422",
    )
    max_concurrency: int = Field(default=2, ge=1, description="inferences running at once")
    max_queue: int = Field(
        default=16,
        ge=0,
        description="requests waiting for an inference slot; beyond: 503 + Retry-After",
    )
    torch_threads: int | None = Field(
        default=None,
        ge=1,
        description="torch intra-op threads, and ICP starts side by side, per inference; "
        "default: CPU cores // max_concurrency (>= 1)",
    )
    host: str = Field(default="127.0.0.1", description="interface to listen on")
    port: int = Field(default=8000, ge=0, le=65535, description="TCP port to listen on")
    workers: int = Field(
        default=1, ge=1, description="uvicorn worker processes (each loads the model)"
    )
    max_connections: int | None = Field(
        default=256, ge=1, description="open connections per worker before uvicorn answers 503"
    )
    rerun: str | None = Field(
        default=None,
        description="log every served prediction to this .rrd file or viewer host:port",
    )
    log_level: Literal["critical", "error", "warning", "info", "debug", "trace"] = "info"
    drain_delay_s: float = Field(
        default=2.0,
        ge=0.0,
        le=60.0,
        description="on SIGTERM, seconds /readyz answers 503 'draining' (and requests are "
        "still taken) before the server stops accepting, so a load balancer can take it out",
    )
    api_token: SecretStr | None = Field(
        default=None,
        description="bearer token every route but /healthz and /readyz needs "
        "(Authorization: Bearer <token>); None: no access control",
    )
    api_token_file: Path | None = Field(
        default=None,
        description="a file holding the bearer token (a Docker secret); wins over api_token",
    )

    @field_validator("api_token")
    @classmethod
    def _check_token(cls, v: SecretStr | None) -> SecretStr | None:
        if v is not None and not v.get_secret_value().strip():
            raise ValueError("the API token must not be empty")
        return v

    @field_validator("api_token_file")
    @classmethod
    def _check_token_file(cls, v: Path | None) -> Path | None:
        if v is not None:
            try:
                text = v.read_text(encoding="utf-8").strip()
            except (OSError, UnicodeDecodeError) as exc:
                raise ValueError(f"{v}: cannot read the API token file: {exc}") from None
            if not text:
                raise ValueError(f"{v}: the API token file is empty")
        return v

    def token(self) -> str | None:
        """The bearer token (from :attr:`api_token_file`, else :attr:`api_token`), or None."""
        if self.api_token_file is not None:
            return self.api_token_file.read_text(encoding="utf-8").strip()
        if self.api_token is not None:
            return self.api_token.get_secret_value().strip()
        return None

    @field_validator("extrinsic")
    @classmethod
    def _check_extrinsic(cls, v: Path | None) -> Path | None:
        if v is not None:
            try:
                load_extrinsic(v)
            except BinposeError as exc:
                raise ValueError(str(exc)) from None
        return v

    @field_validator("bin")
    @classmethod
    def _check_bin(cls, v: str | None) -> str | None:
        if v is not None and v.strip().lower() != AUTO:
            try:
                BinCatalogue().get(v)
            except BinposeError as exc:
                raise ValueError(str(exc)) from None
        return v

    @field_validator("z_range_mm")
    @classmethod
    def _check_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        return check_working_range(v)
