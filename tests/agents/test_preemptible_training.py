"""Training that survives a reclaimed machine: a SlotDiT run defined by its whole schedule
(cosine learning rate over all its steps, EMA by step) with a compact training state
(float16 weights and EMA, no optimiser moments) continues on a fresh copy of only the files a
session commits, on the schedule of an uninterrupted run, to its last step."""

from __future__ import annotations

import csv
import shutil

import pytest
import torch
from safetensors import safe_open

from agents import training_loop
from agents.checkpoint import COMPACT_TRAIN_STATE, TRAIN_STATE
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.model import DiTConfig
from agents.slotdit.train import TrainConfig, lr_at, train_slotdit
from agents.state_slots import state_slots

TINY = DiTConfig(preset="tiny", hidden=32, depth=1, heads=2, window=4)
DIFF = DiffusionConfig(window=4, history=2)
COMMITTED = ("config.json", "manifest.json", "model.safetensors", COMPACT_TRAIN_STATE,
             "train.csv", "val.csv")


def _rows(folder) -> list[dict[str, str]]:
    with open(folder / "train.csv") as f:
        return list(csv.DictReader(f))


def test_a_compact_cosine_run_goes_on_from_its_committed_files_on_the_same_schedule(
        lt_dataset, tmp_path, monkeypatch):
    lat = state_slots(lt_dataset, progress=False).save(tmp_path / "state.safetensors")
    tcfg = TrainConfig(steps=16, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=2, lr=3e-3, lr_schedule="cosine", train_state="compact")
    kw = dict(val_every=4, ckpt_every=4, log_every=1, progress=False)
    train_slotdit(lat, tmp_path / "whole", TINY, DIFF, tcfg, **kw)

    # a piece stops at its time budget with a checkpoint, as a session before its machine is
    # reclaimed; a fresh checkout has only the files the session committed
    clock = iter(range(10**6))
    monkeypatch.setattr(training_loop, "time", type("Clock", (), {"monotonic": lambda: next(clock)}))
    first = train_slotdit(lat, tmp_path / "piece", TINY, DIFF, tcfg, max_minutes=22 / 60, **kw)
    monkeypatch.undo()
    stopped = first["step"]
    assert 4 < stopped < 16, first
    fresh = tmp_path / "fresh-checkout"
    fresh.mkdir()
    for name in COMMITTED:
        if (tmp_path / "piece" / name).exists():
            shutil.copy2(tmp_path / "piece" / name, fresh / name)
    assert not (tmp_path / "piece" / TRAIN_STATE).exists()
    with safe_open(str(fresh / COMPACT_TRAIN_STATE), "pt") as f:
        keys, meta = list(f.keys()), f.metadata()
        assert all(f.get_tensor(k).dtype == torch.float16 for k in keys
                   if f.get_tensor(k).is_floating_point())
    assert meta["optimizer"] == "not kept" and int(meta["step"]) == stopped
    size = (fresh / COMPACT_TRAIN_STATE).stat().st_size
    weights = (fresh / "model.safetensors").stat().st_size
    assert size < 2.3 * weights             # net + EMA in float16: twice the shipped weights

    last = train_slotdit(lat, fresh, TINY, DIFF, tcfg, **kw)
    assert last["step"] == 16
    rows, whole = _rows(fresh), _rows(tmp_path / "whole")
    assert [int(r["step"]) for r in rows] == list(range(1, 17))
    for r, w in zip(rows, whole):
        step = int(r["step"]) - 1
        expect = lr_at(tcfg, step, None if step < stopped else stopped)
        assert float(r["lr"]) == pytest.approx(expect, rel=1e-6)
        if step < stopped or step >= stopped + tcfg.warmup_steps:
            assert float(r["lr"]) == pytest.approx(float(w["lr"]), rel=1e-6)
    assert float(rows[-1]["lr"]) == pytest.approx(tcfg.lr * tcfg.min_lr_ratio, rel=1e-3)
    # the cosine schedule cannot be stretched on a resume
    with pytest.raises(ValueError, match="training fields that differ: steps"):
        train_slotdit(lat, fresh, TINY, DIFF, TrainConfig(**{**tcfg.__dict__, "steps": 20}), **kw)
