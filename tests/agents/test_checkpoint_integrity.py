"""Damaged weights are refused on load, naming the file: the REAL shipped checkpoints, copied
to a temporary folder (``SANDBOX_CHECKPOINTS``) and damaged there (tensor bytes zeroed, random
bytes, a NaN in a run folder's tensor, a removed manifest)."""

import json
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from safetensors.torch import load_file, save_file

from agents.checkpoint import (ENV_VAR, HASHES, MANIFEST, SHIPPED, WEIGHTS, CheckpointError,
                               file_sha256, image_size)
from agents.control.factories import make_slotdit_agent, make_slotdit_state_agent
from agents.idm.train import load_idm
from agents.ship import ship
from agents.slotdit.predictor import load_predictor
from sandbox.registry import get_task

ROOT = Path(__file__).resolve().parents[2]
TASK = "lt-block4-b2b"


@pytest.fixture
def checkpoints(tmp_path, monkeypatch):
    """A copy of the shipped checkpoints, which the agents load from."""
    root = tmp_path / "checkpoints"
    shutil.copytree(SHIPPED, root)
    monkeypatch.setenv(ENV_VAR, str(root))
    return root


def data_region(path: Path) -> tuple[int, int]:
    """Where a safetensors file's tensor bytes lie: after the 8-byte length and the header."""
    (header,) = struct.unpack("<Q", path.read_bytes()[:8])
    return 8 + header, path.stat().st_size


def damage(path: Path, how: str) -> None:
    """Zero or randomise the tensor bytes of ``path``, keeping its header intact."""
    start, end = data_region(path)
    raw = bytearray(path.read_bytes())
    fill = (bytes(end - start) if how == "zeroed"
            else np.random.default_rng(0).bytes(end - start))
    raw[start:end] = fill
    path.write_bytes(bytes(raw))
    load_file(str(path))  # still a readable safetensors file: only the hash can tell


def test_every_shipped_manifest_records_its_weights_hash():
    for manifest in sorted(SHIPPED.glob(f"*/{MANIFEST}")):
        recorded = json.loads(manifest.read_text()).get(HASHES)
        assert recorded == {WEIGHTS: file_sha256(manifest.parent / WEIGHTS)}, manifest


@pytest.mark.parametrize("how", ["zeroed", "random"])
def test_damaged_predictor_weights_are_refused_naming_the_file(checkpoints, how):
    weights = checkpoints / "slotdit_lt_block4_state" / WEIGHTS
    damage(weights, how)
    with pytest.raises(CheckpointError, match="damaged") as err:
        load_predictor(weights.parent)
    assert str(weights) in str(err.value) and "python -m agents ship" in str(err.value)


@pytest.mark.parametrize("how", ["zeroed", "random"])
def test_damaged_idm_weights_are_refused_by_the_factory_before_any_episode(checkpoints, how):
    """The evaluator asks the factory for its provenance before any episode runs."""
    weights = checkpoints / "idm_lt_block4_state" / WEIGHTS
    damage(weights, how)
    with pytest.raises(CheckpointError, match="damaged") as err:
        make_slotdit_state_agent.provenance(get_task(TASK))
    assert str(weights) in str(err.value)
    with pytest.raises(CheckpointError, match="damaged"):
        load_idm(weights.parent)


def test_undamaged_copies_still_load(checkpoints):
    load_idm(checkpoints / "idm_lt_block4_state")
    load_predictor(checkpoints / "slotdit_lt_block4_state")
    roles = make_slotdit_state_agent.provenance(get_task(TASK))
    assert set(roles) == {"predictor", "idm"}


def test_nan_in_a_run_folder_without_manifest_is_refused(checkpoints):
    """A training run has no manifest (no hash to check): the finiteness check names it."""
    run = checkpoints / "idm_lt_block4_state"
    (run / MANIFEST).unlink()
    state = load_file(str(run / WEIGHTS))
    name = next(k for k, v in state.items() if v.is_floating_point() and v.numel() > 1)
    state[name] = state[name].clone()
    state[name].view(-1)[1] = float("nan")
    save_file(state, str(run / WEIGHTS))
    with pytest.raises(CheckpointError, match="NaN") as err:
        load_idm(run)
    assert str(run / WEIGHTS) in str(err.value) and name in str(err.value)


def test_removed_manifest_says_what_is_missing(checkpoints):
    slots = checkpoints / "slots_lt_block4_wide"
    (slots / MANIFEST).unlink()
    for ask in (lambda: image_size(slots),
                lambda: make_slotdit_agent.observation_size(get_task(TASK))):
        with pytest.raises(CheckpointError) as err:
            ask()
        message = str(err.value)
        assert str(slots) in message and MANIFEST in message
        assert "python -m agents ship" in message and "None" not in message


def test_ship_records_the_hash_that_loading_checks(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    for name in ("config.json", WEIGHTS):
        shutil.copy(SHIPPED / "idm_lt_block4_state" / name, run / name)
    dest = ship(run, tmp_path / "shipped", ["python -m agents train-idm ..."], {})
    manifest = json.loads((dest / MANIFEST).read_text())
    assert manifest[HASHES] == {WEIGHTS: file_sha256(dest / WEIGHTS)}
    load_idm(dest)
    damage(dest / WEIGHTS, "zeroed")
    with pytest.raises(CheckpointError, match="damaged"):
        load_idm(dest)


def test_eval_with_damaged_weights_exits_before_any_episode(checkpoints, tmp_path):
    weights = checkpoints / "slotdit_lt_block4_state" / WEIGHTS
    damage(weights, "zeroed")
    out = tmp_path / "eval"
    proc = _eval(checkpoints, tmp_path, "slotdit-state")
    assert proc.returncode != 0, proc.stdout
    assert str(weights) in proc.stderr and "damaged" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (out / "results.json").exists()
    assert "episodes succeeded" not in proc.stdout



def _eval(checkpoints: Path, tmp_path: Path, agent: str, *extra: str):
    return subprocess.run(
        [sys.executable, "-m", "sandbox", "eval", "--task", TASK, "--agent", agent,
         "--episodes", "2", "--max-steps", "3", "--no-video", "--no-progress",
         "--out", str(tmp_path / "eval"), *extra],
        capture_output=True, text=True, timeout=600, cwd=tmp_path,
        env={**os.environ, ENV_VAR: str(checkpoints), "PYTHONPATH": str(ROOT)})


@pytest.mark.parametrize("extra", [(), ("--image-size", "64x64")], ids=["default", "sized"])
def test_eval_without_the_slot_manifest_says_what_is_missing(checkpoints, tmp_path, extra):
    slots = checkpoints / "slots_lt_block4_wide"
    (slots / MANIFEST).unlink()
    proc = _eval(checkpoints, tmp_path, "slotdit", *extra)
    assert proc.returncode != 0, proc.stdout
    assert str(slots) in proc.stderr and MANIFEST in proc.stderr
    assert "python -m agents ship" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "eval" / "results.json").exists()
