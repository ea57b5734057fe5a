"""The shared training loop: validation and checkpoint cadence, logs, resuming, bad schedules.
The trainers' own tests (slot model, SlotDiT, IDM, readout) run it with real models."""

import csv

import pytest
import torch

from agents.training_loop import Schedule, run_loop


def _rows(path):
    with path.open() as f:
        return list(csv.DictReader(f))


class _Regression:
    """A real one-weight least-squares fit, so the logged losses are a model's."""

    def __init__(self) -> None:
        self.w = torch.zeros(1, requires_grad=True)
        self.opt = torch.optim.SGD([self.w], lr=0.1)
        self.x = torch.linspace(-1, 1, 16)
        self.saved: list[tuple[int, dict]] = []

    def step(self, step: int) -> dict[str, float]:
        loss = ((self.w * self.x - 2 * self.x) ** 2).mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return {"loss": float(loss.detach()), "lr": 0.1}

    def validate(self, step: int) -> dict[str, float]:
        return {"error": float((self.w.detach() - 2).abs())}

    def checkpoint(self, step: int, wall: float, last: dict) -> None:
        self.saved.append((step, dict(last)))


def test_cadence_logs_and_the_last_step(tmp_path):
    fit = _Regression()
    res = run_loop(tmp_path, "fit", Schedule(steps=11, val_every=4, ckpt_every=3, log_every=5),
                   fit.step, fit.validate, fit.checkpoint, val_fields=["train_loss", "error"],
                   train_fields=["lr", "loss"], progress=False)
    val = _rows(tmp_path / "val.csv")
    assert [int(r["step"]) for r in val] == [4, 8, 11]           # 11: the last step, validated
    assert res["step"] == 11 and res["error"] == pytest.approx(float(val[-1]["error"]))
    errors = [float(r["error"]) for r in val]
    assert errors[0] > errors[1] > errors[2]                       # the fit converges
    assert [s for s, _ in fit.saved] == [3, 6, 9, 11]
    assert fit.saved[1][1]["error"] == pytest.approx(errors[0])    # step 6 saves step 4's scores
    assert [int(r["step"]) for r in _rows(tmp_path / "train.csv")] == [1, 5, 10]
    assert all(float(r["train_loss"]) > 0 for r in val)


def test_a_resumed_run_continues_its_steps_wall_clock_and_logs(tmp_path):
    fit = _Regression()
    first = run_loop(tmp_path, "fit", Schedule(steps=4, val_every=2), fit.step, fit.validate,
                     fit.checkpoint, val_fields=["error"], progress=False)
    more = run_loop(tmp_path, "fit", Schedule(steps=6, val_every=2), fit.step, fit.validate,
                    fit.checkpoint, val_fields=["error"],
                    start=(first["step"], first["wall_s"]), progress=False)
    assert more["step"] == 6 and more["wall_s"] >= first["wall_s"]
    assert [int(r["step"]) for r in _rows(tmp_path / "val.csv")] == [2, 4, 6]
    again = run_loop(tmp_path, "fit", Schedule(steps=6, val_every=2), fit.step, fit.validate,
                     fit.checkpoint, val_fields=["error"], start=(6, more["wall_s"]),
                     progress=False)                  # nothing left to train: scored and saved
    assert again["step"] == 6 and "error" in again and fit.saved[-1][0] == 6


def test_the_deadline_stops_between_validations_and_scores_what_it_saves(tmp_path,
                                                                         stepping_clock):
    fit = _Regression()
    res = run_loop(tmp_path, "fit", Schedule(steps=50, val_every=2, max_minutes=8 / 60),
                   fit.step, fit.validate, fit.checkpoint, val_fields=["error"], progress=False)
    assert res["step"] == 3
    assert fit.saved[-1] == (3, {"error": pytest.approx(float((fit.w.detach() - 2).abs()))})


@pytest.mark.parametrize("bad", [{"steps": 0}, {"val_every": 0}, {"ckpt_every": 0},
                                 {"log_every": 0}])
def test_a_schedule_that_cannot_run_is_refused(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=rf"{name} must be at least 1"):
        Schedule(**{"steps": 10, "val_every": 5, **bad})
