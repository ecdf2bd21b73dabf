"""The epoch core shared by the bin trainer and the cube benchmark (binpose.training.core)."""

from __future__ import annotations

import math

import pytest
import torch

from binpose.errors import BinposeError, CheckpointError
from binpose.rotations import get_config
from binpose.symmetry import NO_SYMMETRY
from binpose.training.core import (
    ResumeState,
    StepSettings,
    eval_batches,
    load_train_state,
    resume_run,
    save_train_state,
    train_epoch_core,
)


class _Net(torch.nn.Module):
    """A small real network: (B, 3, 4, 4) images -> {"rotation": (B, 6)} (GS 6D)."""

    def __init__(self) -> None:
        super().__init__()
        self.bn = torch.nn.BatchNorm2d(3)
        self.fc = torch.nn.Linear(48, 6)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"rotation": self.fc(self.bn(x).flatten(1))}


def _batches(n_batches: int, bs: int = 4, seed: int = 0) -> list[dict[str, torch.Tensor]]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(n_batches):
        q = torch.nn.functional.normalize(torch.randn(bs, 4, generator=g), dim=1)
        x, y, z, w = q.unbind(1)
        R = torch.stack(
            [
                1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
            ],
            dim=1,
        ).reshape(bs, 3, 3)  # fmt: skip
        out.append({"input": torch.randn(bs, 3, 4, 4, generator=g), "R": R})
    return out


CFG = get_config("18")


def _loss(poison_step: int | None = None):
    calls = {"k": 0}

    def loss_fn(out, b):
        loss = CFG.loss(out["rotation"].float(), b["R"])
        k = calls["k"]
        calls["k"] += 1
        if k == poison_step:
            loss = loss * float("nan")
        return loss, {"rot": loss}

    return loss_fn


def test_skip_policy_leaves_out_the_nan_step_and_counts_it() -> None:
    torch.manual_seed(0)
    net = _Net()
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    batches = _batches(3)
    sums = train_epoch_core(
        net,
        batches,
        opt,
        _loss(poison_step=1),
        StepSettings(nan_policy="skip"),
        config=CFG,
        symmetry=NO_SYMMETRY,
    )
    assert sums.skipped == 1
    assert sums.n == 8  # two of the three batches of 4 were stepped
    assert sums.rot_errors_deg.shape == (8,)
    assert math.isfinite(sums.loss) and math.isfinite(sums.parts["rot"])
    assert all(torch.isfinite(p).all() for p in net.parameters())


def test_raise_policy_stops_with_a_hint() -> None:
    torch.manual_seed(0)
    net = _Net()
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    with pytest.raises(BinposeError, match="training loss became nan"):
        train_epoch_core(
            net,
            _batches(2),
            opt,
            _loss(poison_step=0),
            StepSettings(nan_policy="raise"),
            config=CFG,
            symmetry=NO_SYMMETRY,
            desc="run-x",
        )


def test_step_learning_rate_and_max_steps() -> None:
    torch.manual_seed(0)
    net = _Net()
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    seen: list[int] = []

    def lr_at(k: int) -> float:
        seen.append(k)
        return 0.01 * (k + 1)

    sums = train_epoch_core(
        net,
        _batches(5),
        opt,
        _loss(),
        StepSettings(),
        config=CFG,
        symmetry=NO_SYMMETRY,
        lr_at=lr_at,
        max_steps=3,
    )
    assert seen == [0, 1, 2]
    assert opt.param_groups[0]["lr"] == pytest.approx(0.03)
    assert sums.n == 12


def test_bad_step_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="nan_policy"):
        StepSettings(nan_policy="ignore")
    with pytest.raises(ValueError, match="precision"):
        StepSettings(precision="fp16")


def test_eval_batches_runs_in_eval_mode_without_grad_and_restores_the_mode() -> None:
    net = _Net().train()
    batches = _batches(3)
    for b, out in eval_batches(net, batches, StepSettings()):
        assert not net.training
        assert not out["rotation"].requires_grad
        assert b["input"].shape == (4, 3, 4, 4)
        break  # abandoned early: the mode still comes back
    assert net.training
    # eval mode: the running statistics, not the batch's, so outputs do not depend on the
    # other samples of the batch
    one = next(iter(eval_batches(net, [{"input": batches[0]["input"][:1]}], StepSettings())))
    four = next(iter(eval_batches(net, [{"input": batches[0]["input"]}], StepSettings())))
    torch.testing.assert_close(one[1]["rotation"][0], four[1]["rotation"][0])


def test_train_state_round_trip(tmp_path) -> None:
    torch.manual_seed(0)
    net = _Net()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    train_epoch_core(
        net, _batches(2), opt, _loss(), StepSettings(), config=CFG, symmetry=NO_SYMMETRY
    )
    g = torch.Generator().manual_seed(5)
    state = ResumeState(
        epoch=3,
        history=[{"epoch": 1}, {"epoch": 2}, {"epoch": 3}],
        optimizer_state=opt.state_dict(),
        rng_state={"generator": g.get_state()},
        best_epoch=2,
        best_val={"mean": 4.5},
        extra={"train_seconds": 12.5},
    )
    path = save_train_state(tmp_path / "last.pt", net, state, {"protocol": {"a": 1}, "seed": 7})
    weights, back, meta = load_train_state(path)
    assert back.epoch == 3 and back.history == state.history
    assert back.best_epoch == 2 and back.best_val == {"mean": 4.5}
    assert back.extra == {"train_seconds": 12.5}
    assert meta["seed"] == 7 and meta["protocol"] == {"a": 1}
    assert torch.equal(back.rng_state["generator"], g.get_state())
    for k, v in net.state_dict().items():
        assert torch.equal(weights[k], v)
    opt2 = torch.optim.Adam(_Net().parameters(), lr=1e-3)
    opt2.load_state_dict(back.optimizer_state)  # a usable optimiser state
    assert not list(tmp_path.glob("*.tmp*"))


def test_load_train_state_refuses_files_without_a_resume_state(tmp_path) -> None:
    bad = tmp_path / "garbage.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match=r"garbage\.pt"):
        load_train_state(bad)
    best = tmp_path / "best.pt"
    torch.save({"format": "binpose-train-state", "weights": {}, "epoch": None}, best)
    with pytest.raises(CheckpointError, match=r"not a last\.pt"):
        load_train_state(best)
    other = tmp_path / "other.pt"
    torch.save({"format": "something-else"}, other)
    with pytest.raises(CheckpointError, match="not a binpose training state"):
        load_train_state(other)


def test_resume_run_refuses_or_restarts_as_its_driver_asks(tmp_path) -> None:
    net = _Net()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    state = ResumeState(epoch=2, history=[{}, {}], optimizer_state=opt.state_dict(), rng_state={})
    path = save_train_state(tmp_path / "last.pt", net, state, {"seed": 7})

    def seed_changes(seed: int):
        return lambda stored: [] if stored["meta"]["seed"] == seed else [f"seed was 7, now {seed}"]

    resumed = resume_run(path, seed_changes(7))
    assert resumed is not None and resumed.state.epoch == 2 and resumed.payload["meta"]["seed"] == 7
    assert all(torch.equal(resumed.weights[k], v) for k, v in net.state_dict().items())
    with pytest.raises(BinposeError, match=r"last\.pt: cannot resume this run: seed was 7, now 8"):
        resume_run(path, seed_changes(8))  # binpose train: never continue under other settings
    assert resume_run(path, seed_changes(8), on_change="restart") is None  # cube benchmark
    assert resume_run(tmp_path / "none.pt", seed_changes(7)) is None  # nothing to resume
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(BinposeError, match=r"cannot resume: .*bad\.pt"):
        resume_run(bad, seed_changes(7))
    assert resume_run(bad, seed_changes(7), on_change="restart") is None
    with pytest.raises(ValueError, match="on_change"):
        resume_run(path, seed_changes(7), on_change="ignore")
