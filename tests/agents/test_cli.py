"""The command line derived from the commands' dataclasses (agents.cli): every command's
help names each of its flags with help text, override flags reach the configs, and a field
left out keeps the preset's or the init checkpoint's value."""

import json
import re
from dataclasses import asdict, fields, is_dataclass

import pytest

from agents.__main__ import TRAINING
from agents.cli import COMMANDS, parse, train_slotdit, train_slots
from agents.cli.common import Training, field_docs
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.model import PRESETS as DIT_PRESETS
from agents.slotdit.model import DiTConfig
from agents.slotdit.train import TrainConfig
from agents.slots.config import PRESETS as SLOT_PRESETS


def _help(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        parse([*argv, "--help"])
    assert exc.value.code == 0
    return " ".join(re.sub(r"[│╭╮╰╯─•]", " ", capsys.readouterr().out).split())


def _flags(cls, prefix=""):
    """The flags of a dataclass of arguments, nested groups as ``--group.field``."""
    for f in fields(cls):
        if is_dataclass(f.type) or is_dataclass(getattr(f, "default_factory", None)):
            yield from _flags(f.default_factory, f"{prefix}{f.name}.")
        else:
            yield f, "--" + prefix + f.name.replace("_", "-")


@pytest.fixture
def wide(monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")


def test_the_help_lists_every_command_with_its_whole_description(capsys, wide):
    text = _help(capsys, [])
    for name, module in COMMANDS.items():
        assert name in text and " ".join(module.Args.__doc__.split()) in text


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_commands_help_names_every_field_with_help(command, capsys, wide):
    args = COMMANDS[command].Args
    text = _help(capsys, [command])
    docs = {k: v for base in reversed(args.__mro__) if is_dataclass(base)
            for k, v in field_docs(base).items()}
    missing = [f.name for f in fields(args) if not docs.get(f.name)]
    assert not missing, f"{command}: fields without a docstring: {missing}"
    for f, flag in _flags(args):
        if "Positional" in str(f.type):               # named by its help
            assert " ".join(docs[f.name].split()[:4]) in text, (command, f.name)
        else:
            assert flag in text, (command, flag)
    assert (command in TRAINING) == issubclass(args, Training)    # the malloc re-exec


def test_override_flags_reach_the_configs_and_the_rest_keeps_the_presets():
    base = ["train-slotdit", "--latents", "a.safetensors", "--out", "run"]
    cfg, dcfg, tcfg = train_slotdit.configs(parse(
        [*base, "--dit.hidden", "256", "--diffusion.sampling-steps", "10", "--train.lr", "1e-4",
         "--dit.window", "6", "--steps", "7", "--idm", "idm_ckpt"]))
    assert cfg == DIT_PRESETS["cpu"].with_(hidden=256, window=6)
    assert dcfg == DiffusionConfig(sampling_steps=10, window=6)
    assert tcfg == TrainConfig(lr=1e-4, steps=7, idm="idm_ckpt")
    cfg, dcfg, tcfg = train_slotdit.configs(parse([*base, "--preset", "paper"]))
    assert (cfg, dcfg, tcfg) == (DIT_PRESETS["paper"], DiffusionConfig(), TrainConfig())
    with pytest.raises(SystemExit, match="bad SlotDiT config: .*head dimension"):
        train_slotdit.configs(parse([*base, "--dit.hidden", "100"]))
    slots = ["train-slots", "--data", "d", "--out", "run", "--preset", "cpu-cliport"]
    cfg = train_slots.slot_config(parse(
        [*slots, "--slots.lr", "1e-4", "--slots.crop", "0.4", "1", "0", "1", "--steps", "9",
         "--slots.mask-supervision", "False"]))
    assert cfg == SLOT_PRESETS["cpu-cliport"].with_(lr=1e-4, crop=(0.4, 1.0, 0.0, 1.0),
                                                   total_steps=9, mask_supervision=False)
    assert train_slots.slot_config(parse(slots)) is SLOT_PRESETS["cpu-cliport"]


def test_a_fine_tune_keeps_the_inits_fields_that_no_flag_changes(tmp_path):
    theirs = DiTConfig(preset="tiny", hidden=32, depth=1, heads=2, window=4)
    recipe = DiffusionConfig(window=4, history=2, context_prob=0.5, guidance_scale=2.0)
    (tmp_path / "init").mkdir()
    (tmp_path / "init" / "config.json").write_text(json.dumps(
        {"kind": "slotdit", "config": asdict(theirs), "diffusion": asdict(recipe)}))
    base = ["train-slotdit", "--latents", "a", "--out", "b", "--init", str(tmp_path / "init")]
    cfg, dcfg, tcfg = train_slotdit.configs(parse(base))
    assert (cfg, dcfg, tcfg) == (theirs, recipe, TrainConfig())
    cfg, dcfg, _ = train_slotdit.configs(parse(
        [*base, "--diffusion.context-prob", "0.0", "--dit.depth", "2"]))
    assert cfg == theirs.with_(depth=2)
    assert dcfg == DiffusionConfig(**{**asdict(recipe), "context_prob": 0.0})
    with pytest.raises(SystemExit, match="--preset 'cpu', but --init .* is a 'tiny' SlotDiT"):
        train_slotdit.configs(parse([*base, "--preset", "cpu"]))


def test_list_arguments_need_a_value_and_unknown_flags_are_refused(capsys):
    with pytest.raises(SystemExit, match="encode-text: --latents needs at least one value"):
        parse(["encode-text", "--latents", "--out", "x"])
    with pytest.raises(SystemExit, match="plot-curves: RUNS needs at least one value"):
        parse(["plot-curves", "--out", "x.png"])
    with pytest.raises(SystemExit):
        parse(["train-slotdit", "--latents", "a", "--out", "b", "--set", "hidden=32"])
    assert "--set" in capsys.readouterr().err
    args = parse(["ship", "run", "--dest", "d", "--command", "a b", "--command", "c"])
    assert args.run == "run" and args.command == ["a b", "c"]
