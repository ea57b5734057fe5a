"""Training and scoring commands, ``python -m agents COMMAND ...``: each command is a module
here with a dataclass of its arguments (``Args``: one field per flag, its docstring the
flag's help) and ``run(args) -> int``; the command line is derived from the dataclasses."""

from __future__ import annotations

import sys
from types import ModuleType
from typing import Any

import tyro

from agents.cli import (
    burst,
    compact_latents,
    encode_latents,
    encode_text,
    eval_plans,
    eval_slots,
    imagine_latents,
    import_burst,
    plot_curves,
    plot_success,
    ship,
    train_idm,
    train_readout,
    train_slotdit,
    train_slots,
)
from agents.cli.common import check_lists

COMMANDS: dict[str, ModuleType] = {
    "train-slots": train_slots,
    "eval-slots": eval_slots,
    "encode-latents": encode_latents,
    "encode-text": encode_text,
    "compact-latents": compact_latents,
    "train-slotdit": train_slotdit,
    "imagine-latents": imagine_latents,
    "train-idm": train_idm,
    "train-readout": train_readout,
    "eval-plans": eval_plans,
    "burst": burst,
    "import-burst": import_burst,
    "ship": ship,
    "plot-curves": plot_curves,
    "plot-success": plot_success,
}
DESCRIPTION = "Training and scoring commands of the slot model, SlotDiT, the IDM and the readout."


def parse(argv: list[str]) -> Any:
    """The arguments of ``python -m agents ARGV``: an instance of the command's ``Args``."""
    args = tyro.extras.subcommand_cli_from_dict(
        {name: module.Args for name, module in COMMANDS.items()}, prog="python -m agents",
        description=DESCRIPTION, args=argv, config=(tyro.conf.FlagCreatePairsOff,))
    check_lists(args, command_of(args))
    return args


def command_of(args: Any) -> str:
    return next(name for name, module in COMMANDS.items() if isinstance(args, module.Args))


def main(argv: list[str] | None = None) -> int:
    args = parse(list(sys.argv[1:] if argv is None else argv))
    return COMMANDS[command_of(args)].run(args)
