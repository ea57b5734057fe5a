"""``--device``: where the training and sampling commands run. On this CPU machine the names
are checked and the CPU runs are recorded; where torch sees a CUDA GPU, the slot model, SlotDiT
and the IDM trained there take the same steps as on the CPU, a GPU run resumes on the CPU, and
slots encoded there are the CPU's. ``SANDBOX_TEST_DEVICE`` names the device compared with the
CPU (default ``cuda``; ``cpu`` runs the comparisons' code paths on a machine without a GPU)."""

import csv
import json
import os

import pytest
import torch

from agents.device import resolve
from agents.idm.train import train_idm
from agents.latents import Latents
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.model import DiTConfig
from agents.slotdit.predictor import load_predictor
from agents.slotdit.train import TrainConfig, train_slotdit
from agents.state_slots import state_slots

TINY = DiTConfig(preset="tiny", hidden=32, depth=1, heads=2, window=4)
DIFF = DiffusionConfig(window=4, history=2)
TCFG = TrainConfig(steps=3, batch_size=4, val_episodes=2, val_sampling_steps=2, warmup_steps=1)
OTHER = os.environ.get("SANDBOX_TEST_DEVICE", "cuda")
cuda = pytest.mark.skipif(OTHER.startswith("cuda") and not torch.cuda.is_available(),
                          reason="torch sees no CUDA GPU")


def _losses(run) -> list[float]:
    with open(run / "train.csv") as f:
        return [float(r["loss"]) for r in csv.DictReader(f)]


def test_device_names_resolve_here_or_are_refused_with_the_valid_ones():
    assert resolve("cpu") == torch.device("cpu")
    assert resolve("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    for bad in ("gpu", "cuda:x", "CPU", ""):
        with pytest.raises(ValueError, match="must be one of auto, cpu, cuda, cuda:N"):
            resolve(bad)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="sees no CUDA GPU; valid here: cpu, auto"):
            resolve("cuda:0")
    else:
        n = torch.cuda.device_count()
        with pytest.raises(ValueError, match=f"torch sees {n} CUDA GPU"):
            resolve(f"cuda:{n}")


def test_cli_refuses_an_unknown_device_and_records_where_a_run_ran(lt_dataset, tmp_path):
    from agents.__main__ import main

    lat = state_slots(lt_dataset, progress=False).save(tmp_path / "state.safetensors")
    common = ["--latents", str(lat), "--no-progress", "--no-malloc-tuning"]
    dit = ["train-slotdit", *common, "--steps", "1", "--dit.hidden", "32", "--dit.depth", "1",
           "--dit.heads", "2", "--train.batch-size", "2", "--train.val-sampling-steps", "2"]
    with pytest.raises(SystemExit, match="train-slotdit: --device must be one of auto, cpu"):
        main([*dit, "--out", str(tmp_path / "bad"), "--device", "tpu"])
    assert not (tmp_path / "bad").exists()          # refused before anything was written
    assert main([*dit, "--out", str(tmp_path / "dit"), "--device", "cpu"]) == 0
    assert json.loads((tmp_path / "dit" / "config.json").read_text())["device"] == "cpu"
    assert main(["train-idm", *common, "--steps", "2", "--out", str(tmp_path / "idm"),
                 "--device", "cpu"]) == 0
    assert json.loads((tmp_path / "idm" / "config.json").read_text())["device"] == "cpu"


@cuda
def test_slotdit_on_the_gpu_takes_the_cpus_steps_and_resumes_on_the_cpu(lt_dataset, tmp_path):
    lat_path = state_slots(lt_dataset, progress=False).save(tmp_path / "state.safetensors")
    here, there = tmp_path / "cpu", tmp_path / "other"
    for dev, run in (("cpu", here), (OTHER, there)):
        train_slotdit(lat_path, run, TINY, DIFF, TCFG, val_every=3, log_every=1,
                      progress=False, device=dev)
    # the same batches, levels and noise (drawn on the CPU); TF32 and kernels differ a little
    assert _losses(there) == pytest.approx(_losses(here), rel=0.05)
    meta = json.loads((there / "config.json").read_text())
    assert meta["device"] == str(resolve(OTHER)) and ("gpu" in meta) == OTHER.startswith("cuda")
    train_slotdit(lat_path, there, TINY, DIFF, TrainConfig(**{**TCFG.__dict__, "steps": 5}),
                  val_every=5, log_every=1, progress=False, device="cpu")
    assert len(_losses(there)) == 5
    pred = load_predictor(there, sampling_steps=2).to(OTHER)
    lat = Latents.load(lat_path)
    ctx = lat.slots[lat.episode(0)][None, :1]
    out = pred.rollout(ctx, 3, [lat.instructions[0]], generator=torch.Generator().manual_seed(0))
    assert out.device == ctx.device and out.shape == (1, 3, *lat.slots.shape[1:])


@cuda
def test_idm_on_the_gpu_takes_the_cpus_steps(lt_dataset, tmp_path):
    lat_path = state_slots(lt_dataset, progress=False).save(tmp_path / "state.safetensors")
    here, there = (train_idm(lat_path, tmp_path / name, steps=4, batch_size=8, val_every=4,
                             progress=False, device=dev)
                   for name, dev in (("cpu", "cpu"), ("other", OTHER)))
    assert there["mse"] == pytest.approx(here["mse"], rel=0.05)


@cuda
def test_slot_model_on_the_gpu_trains_and_encodes_as_on_the_cpu(lt_dataset, tiny_slots,
                                                                tmp_path):
    from agents.slots.encode import encode_slots
    from agents.slots.train import load_model, train_slots

    cfg = tiny_slots.with_(total_steps=3, centre_loss_weight=1.0, decoder_pos="relative")
    here, there = tmp_path / "cpu", tmp_path / "other"
    for dev, run in (("cpu", here), (OTHER, there)):
        torch.manual_seed(0)
        train_slots(cfg, lt_dataset, run, val_every=3, ckpt_every=3, log_every=1,
                    val_clips=2, progress=False, device=dev)
    assert _losses(there) == pytest.approx(_losses(here), rel=0.05)
    assert json.loads((there / "config.json").read_text())["device"] == str(resolve(OTHER))
    model = load_model(here)
    slots = [encode_slots(model, lt_dataset, "tiny", max_episodes=2, progress=False,
                          device=dev).slots for dev in ("cpu", OTHER)]   # moves the model
    assert slots[1].device.type == "cpu"
    assert torch.allclose(slots[1], slots[0], atol=1e-3)
