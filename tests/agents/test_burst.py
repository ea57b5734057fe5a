"""The GPU burst's dry run on the CPU: ``bench/gpu_burst.sh``, the one call made on a GPU
machine, at tiny sizes for a 30 s budget, on a real compact cache of real slots with an IDM
trained on it; its shards and manifest fit what the device brings back (at most 8 files of
16 MiB), ``import-burst`` makes a checkpoint of them with the same weights, and a damaged
shard is refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from agents.checkpoint import WEIGHTS
from agents.cli import main as agents_main
from agents.latents import Latents
from agents.slotdit.predictor import load_predictor
from agents.slots.encode import encode_slots
from agents.slots.model import SlotModel

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cache_and_idm(lt_dataset, tiny_slot_config, tmp_path_factory):
    root = tmp_path_factory.mktemp("burst-cache")
    torch.manual_seed(0)
    lat = encode_slots(SlotModel(tiny_slot_config).eval(), lt_dataset, "tiny", seed=3,
                       progress=False)
    lat.split([0, 1, 2, 3]).save(root / "train-full.safetensors")
    lat.split([4, 5]).save(root / "val-full.safetensors")
    assert agents_main(["compact-latents", "--latents", str(root / "train-full.safetensors"),
                        "--val-latents", str(root / "val-full.safetensors"), "--k", "6",
                        "--out", str(root / "cache")]) == 0
    assert agents_main(["train-idm", "--latents", str(root / "cache" / "train.safetensors"),
                        "--out", str(root / "idm"), "--steps", "20", "--no-progress"]) == 0
    return root / "cache", root / "idm"


def test_the_burst_dry_run_writes_shards_that_import_as_a_checkpoint(cache_and_idm, tmp_path):
    cache, idm = cache_and_idm
    out = tmp_path / "out"
    env = {**os.environ, "OUT": str(out), "CACHE": str(cache), "IDM": str(idm),
           "SIZES": "32x1 64x2", "BUDGET_MIN": "0.5", "BATCH": "8", "DEVICE": "cpu",
           "PYTHON": sys.executable, "PYTHONPATH": str(ROOT),
           "EXTRA": "--score-episodes 2 --score-horizon 3 --no-progress"}
    run = subprocess.run(["bash", str(ROOT / "bench" / "gpu_burst.sh")], env=env,
                         capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stderr[-3000:]
    files = [p for p in out.iterdir() if not p.name.startswith(".")]
    assert len(files) <= 8 and all(p.stat().st_size <= 16 * 2**20 for p in files)
    manifest = json.loads((out / "manifest.json").read_text())
    assert [m["size"] for m in manifest["models"]] == ["32x1", "64x2"]
    for m in manifest["models"]:
        assert m["steps"] > 5 and m["latents"]["compact"]["k"] == 6
        for part in ("train", "val"):
            assert 0.0 < m["scores"][part]["plan"] < 100.0
    assert 25 <= manifest["wall_s"] < 300
    ckpt = tmp_path / "ckpt"
    assert agents_main(["import-burst", str(out), "--size", "64x2", "--out", str(ckpt)]) == 0
    pred = load_predictor(ckpt, sampling_steps=2)
    shard = load_file(str(out / manifest["models"][1]["shards"][0]["file"]))
    weights = load_file(str(ckpt / WEIGHTS))
    assert set(shard) == set(weights)
    assert all(torch.equal(shard[k].float(), weights[k].float()) for k in shard)
    lat = Latents.load(cache / "val.safetensors")
    plan = pred.rollout(lat.slots[lat.episode(0)][None, :1], 3, [lat.instructions[0]],
                        generator=torch.Generator().manual_seed(0))
    assert plan.shape == (1, 3, *lat.slots.shape[1:]) and torch.isfinite(plan).all()
    (out / manifest["models"][0]["shards"][0]["file"]).write_bytes(b"not a shard")
    with pytest.raises(SystemExit, match="damaged"):
        agents_main(["import-burst", str(out), "--size", "32x1", "--out", str(tmp_path / "x")])
