"""The readout-consistency term of SlotDiT training: the shipped object-state readout reads the
positions in the DiT's denoised slots and in the true ones, and the DiT is held to the true ones
(real test-split episodes, the shipped slot model and readout)."""

import csv
import json

import pytest
import torch

from agents.__main__ import main
from agents.checkpoint import SHIPPED, CheckpointError, framing, resolve
from agents.latents import Latents
from agents.readout.consistency import ReadoutConsistency
from agents.readout.model import position_errors
from agents.slotdit.diffusion import Diffusion, DiffusionConfig
from agents.slotdit.latent_norm import LatentNorm
from agents.slotdit.model import DiTConfig
from agents.slotdit.train import TrainConfig, train_slotdit
from agents.slots.encode import encode_slots
from agents.slots.train import load_model
from agents.state_slots import state_slots
from sandbox.dataset.generator import GenerateConfig, generate

_AGENT = resolve("slotdit-readout", "language_table", SHIPPED)
SLOTS, READOUT = _AGENT["slots"], _AGENT["readout"]
TINY = DiTConfig(preset="tiny", hidden=32, depth=1, heads=2, window=4)
DIFF = DiffusionConfig(window=4, history=2)


@pytest.fixture(scope="module")
def image_latents(tmp_path_factory):
    """Slots of the shipped slot model for 4 new test-split episodes, framed as it was trained."""
    work = tmp_path_factory.mktemp("readout_consistency")
    generate(GenerateConfig(task="lt-block4-b2b", out=work / "data", episodes=4, split="test",
                            image_size=(224, 224), framing=framing(SLOTS), shard_attempts=3,
                            progress=False))
    lat = encode_slots(load_model(SLOTS), work / "data", str(SLOTS), progress=False)
    return lat.save(work / "slots.safetensors"), work


def _term(path):
    lat = Latents.load(path)
    norm = LatentNorm.fit(lat.slots)
    return lat, norm, ReadoutConsistency.load(READOUT, lat.spec, norm, Diffusion(DIFF))


def test_the_term_grows_with_how_far_the_objects_are_read_apart(image_latents):
    """True frames give 0; frames later in the episode (the arm and a block moved on) give
    more the further along they are; frames given clean and frames at pure noise count for
    nothing."""
    lat, norm, cons = _term(image_latents[0])
    k = torch.tensor([[0, -1, 10, 999]])
    w = cons.frame_weights(k)
    assert w[0, 0] == 0 and w[0, 1] == 0 and 0.99 < w[0, 2] <= 1.0 and w[0, 3] < 0.25
    s = int(lat.offsets[0])
    true = norm.encode(lat.slots[s:s + 4])[None]
    low = torch.full((1, 4), 10)
    assert float(cons.loss(true, true, low)) == pytest.approx(0.0, abs=1e-6)
    near, far = (norm.encode(lat.slots[s + d:s + d + 4])[None] for d in (1, 8))
    assert 0 < float(cons.loss(near, true, low)) < float(cons.loss(far, true, low))
    moved = far.clone().requires_grad_(True)
    given = cons.loss(moved, true, torch.tensor([[0, 0, 999, 999]]))   # nothing counted
    assert float(given.detach()) == 0.0
    given.backward()
    assert torch.count_nonzero(moved.grad) == 0


def test_the_term_trains_the_dit_towards_the_objects_true_places(image_latents, overfit_dit):
    """Overfitting one batch on the term alone: the readout's disagreement falls, and only the
    DiT moves."""
    lat, norm, cons = _term(image_latents[0])
    before = {n: p.clone() for n, p in cons.readout.state_dict().items()}
    losses = overfit_dit(lat, norm, cons.diffusion,
                         lambda x0_pred, x0, k, _: cons.loss(x0_pred, x0, k))
    assert losses[0] > 0 and losses[-1] < 0.3 * losses[0], losses[::10]
    assert all(torch.equal(before[n], p) for n, p in cons.readout.state_dict().items())
    assert all(p.grad is None for p in cons.readout.parameters())


def test_training_with_a_readout_logs_the_term_and_refuses_other_latents(image_latents,
                                                                        lt_dataset, tmp_path):
    path, _ = image_latents
    cli = ["train-slotdit", "--latents", str(path), "--readout", str(READOUT), "--steps", "3",
           "--dit.hidden", "32", "--dit.depth", "1", "--dit.heads", "2", "--dit.window", "4",
           "--diffusion.history", "2",
           "--train.batch-size", "4", "--train.val-episodes", "2",
           "--train.val-sampling-steps", "2", "--train.warmup-steps", "1",
           "--train.readout-weight", "0.002", "--no-progress",
           "--no-malloc-tuning"]
    assert main([*cli, "--out", str(tmp_path / "run")]) == 0
    with open(tmp_path / "run" / "train.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and all(float(r["readout_loss"]) >= 0 for r in rows)
    meta = json.loads((tmp_path / "run" / "config.json").read_text())
    assert meta["train"]["readout"] == str(READOUT) and meta["train"]["readout_weight"] == 0.002
    tcfg = TrainConfig(steps=1, batch_size=2, val_episodes=1, val_sampling_steps=2,
                       warmup_steps=1, readout=str(READOUT))
    state = state_slots(lt_dataset, progress=False).save(tmp_path / "state.safetensors")
    with pytest.raises(CheckpointError, match="reads image slots; the DiT's latents are 'state'"):
        train_slotdit(state, tmp_path / "bad", TINY, DIFF, tcfg, progress=False,
                      auxiliary=ReadoutConsistency.from_config(tcfg))
    other = Latents.load(path)
    other.spec = {**other.spec, "slot_checkpoint": str(tmp_path / "another_slot_model")}
    with pytest.raises(CheckpointError, match="reads the slots of"):
        train_slotdit(other.save(tmp_path / "other.safetensors"), tmp_path / "bad2", TINY,
                      DIFF, tcfg, progress=False, auxiliary=ReadoutConsistency.from_config(tcfg))
    with pytest.raises(ValueError, match="names the loss terms"):      # the config's record
        train_slotdit(other.save(tmp_path / "other.safetensors"), tmp_path / "bad3", TINY,
                      DIFF, tcfg, progress=False)
    with pytest.raises(ValueError, match="readout_weight must be >= 0"):
        TrainConfig(readout_weight=-1.0)


def test_eval_plans_reads_where_the_shipped_image_dit_puts_the_objects(image_latents, tmp_path):
    """``eval-plans --readout``: position_errors is 0 for the true slots; the shipped image
    DiT's plans put the effector nearer its true places than a plan in which nothing moves,
    by the plan's end."""
    path, _ = image_latents
    lat, _, cons = _term(path)
    s = int(lat.offsets[0])
    assert float(position_errors(cons.readout, lat.slots[s:s + 5], lat.slots[s:s + 5]).max()
                 ) == 0.0
    image = resolve("slotdit", "language_table", SHIPPED)
    out = tmp_path / "plans.json"
    assert main(["eval-plans", "--predictor", str(image["predictor"]), "--idm",
                 str(image["idm"]), "--latents", str(path), "--readout", str(READOUT),
                 "--json", str(out)]) == 0
    scores = json.loads(out.read_text())
    assert len(scores["effector_cm"]) == len(scores["blocks_cm"]) == 9
    assert scores["effector_cm"][-1] < scores["effector_cm_static"][-1], scores
    assert scores["readout"] == str(READOUT)
