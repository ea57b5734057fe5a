"""The IDM-consistency term of SlotDiT training: a frozen IDM reads the DiT's denoised slots
and is held to the actions taken (real oracle episodes, a really trained IDM)."""

import csv
import json

import pytest
import torch

from agents.checkpoint import CheckpointError
from agents.idm.consistency import IDMConsistency
from agents.idm.model import IDMConfig
from agents.idm.train import train_idm
from agents.latents import Latents
from agents.slotdit.diffusion import Diffusion, DiffusionConfig
from agents.slotdit.latent_norm import LatentNorm
from agents.slotdit.model import DiTConfig
from agents.slotdit.train import TrainConfig, train_slotdit
from agents.state_slots import state_slots

TINY = DiTConfig(preset="tiny", hidden=32, depth=1, heads=2, window=4)
DIFF = DiffusionConfig(window=4, history=2)


@pytest.fixture(scope="module")
def state_idm(lt_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("consistency")
    lat_path = state_slots(lt_dataset, progress=False).save(root / "state.safetensors")
    train_idm(lat_path, root / "idm", IDMConfig(width=64, depth=2, heads=4, mlp=128),
              steps=300, batch_size=32, lr=1e-3, progress=False)
    return lat_path, root / "idm"


def test_pairs_count_by_their_frames_signal_and_clean_pairs_are_left_out(state_idm):
    lat_path, idm = state_idm
    lat = Latents.load(lat_path)
    diffusion = Diffusion(DIFF)
    cons = IDMConsistency.load(idm, lat.spec, 2, LatentNorm.fit(lat.slots), diffusion)
    k = torch.tensor([[-1, 0, 999, 0], [10, 10, 600, 600]])
    w = cons.pair_weights(k)
    assert w[0, 0] == pytest.approx(1.0, abs=1e-4) and w[0, 1] < 1e-20 and w[0, 2] < 1e-20
    assert 0.99 < w[1, 0] < 1.0 and 0 < w[1, 2] < 0.25
    x = cons.norm.encode(lat.slots[:4])[None].repeat(2, 1, 1, 1).requires_grad_(True)
    acts = lat.actions[:3][None].repeat(2, 1, 1)
    clean = cons.loss(x, torch.full((2, 4), -1), acts)      # nothing to denoise: no pair
    assert float(clean.detach()) == 0.0
    clean.backward()
    assert torch.count_nonzero(x.grad) == 0


def test_the_term_trains_the_dit_towards_the_actions_taken(state_idm, overfit_dit):
    """Overfitting one batch on the term alone: the IDM's error on the denoised slots falls,
    and only the DiT moves."""
    lat_path, idm = state_idm
    lat = Latents.load(lat_path)
    norm = LatentNorm.fit(lat.slots)
    diffusion = Diffusion(DIFF)
    cons = IDMConsistency.load(idm, lat.spec, 2, norm, diffusion)
    before = {n: p.clone() for n, p in cons.idm.state_dict().items()}
    losses = overfit_dit(lat, norm, diffusion, lambda x0_pred, x0, k, starts: cons.loss(
        x0_pred, k, torch.stack([lat.actions[s:s + 3] for s in starts])))
    assert losses[0] > 0 and losses[-1] < 0.3 * losses[0], losses[::10]
    assert all(torch.equal(before[n], p) for n, p in cons.idm.state_dict().items())
    assert all(p.grad is None for p in cons.idm.parameters())


def test_training_with_an_idm_logs_the_term_and_refuses_an_idm_of_other_latents(state_idm,
                                                                                 tmp_path):
    lat_path, idm = state_idm
    tcfg = TrainConfig(steps=3, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=1, idm=str(idm), idm_weight=0.5)
    train_slotdit(lat_path, tmp_path / "run", TINY, DIFF, tcfg, log_every=1, progress=False,
                  auxiliary=IDMConsistency.from_config(tcfg))
    with open(tmp_path / "run" / "train.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 and all(float(r["idm_loss"]) >= 0 for r in rows)
    meta = json.loads((tmp_path / "run" / "config.json").read_text())
    assert meta["train"]["idm"] == str(idm) and meta["train"]["idm_weight"] == 0.5
    other = Latents.load(lat_path)
    other.spec = {**other.spec, "representation": "slots", "slot_checkpoint": "elsewhere"}
    other_path = other.save(tmp_path / "other.safetensors")
    with pytest.raises(CheckpointError, match="representation 'state'; the DiT's latents "
                                              "have 'slots'"):
        train_slotdit(other_path, tmp_path / "bad", TINY, DIFF, tcfg, progress=False,
                      auxiliary=IDMConsistency.from_config(tcfg))
    with pytest.raises(ValueError, match="idm_weight must be >= 0"):
        TrainConfig(idm_weight=-1.0)


def test_a_run_begun_before_a_training_field_existed_resumes(lt_dataset, tmp_path):
    lat_path = state_slots(lt_dataset, progress=False).save(tmp_path / "state.safetensors")
    tcfg = TrainConfig(steps=2, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=1)
    train_slotdit(lat_path, tmp_path / "run", TINY, DIFF, tcfg, progress=False)
    config = tmp_path / "run" / "config.json"
    meta = json.loads(config.read_text())
    for key in ("idm", "idm_weight", "readout", "readout_weight"):
        del meta["train"][key]
    config.write_text(json.dumps(meta))
    res = train_slotdit(lat_path, tmp_path / "run", TINY, DIFF,
                        TrainConfig(**{**tcfg.__dict__, "steps": 3}), progress=False)
    assert res["step"] == 3
