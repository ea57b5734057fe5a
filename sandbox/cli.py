"""``sandbox`` command line: ``sandbox list`` and ``sandbox eval`` (also ``python -m sandbox``).

    sandbox eval --task lt-block4-b2b,lt-block8-b2b --agent random --episodes 50 \
        --seed 0 --out runs/random --workers 2
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

from sandbox.evaluate import TASK_DEFAULT
from sandbox.registry import UnknownNameError



def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be non-negative, got {value}")
    return value


def _image_size(text: str) -> tuple[int, int] | str | None:
    """``HxW`` (e.g. 180x320), ``none`` for no observation image, ``default`` for the task's."""
    if text.strip().lower() == "none":
        return None
    if text.strip().lower() == TASK_DEFAULT:
        return TASK_DEFAULT
    parts = text.lower().split("x")
    try:
        h, w = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW such as 180x320, got {text!r}") from None
    if h <= 0 or w <= 0:
        raise argparse.ArgumentTypeError(f"sizes must be positive, got {text!r}")
    return h, w


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sandbox", description="MuJoCo tabletop sandbox: list tasks and agents, evaluate."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="{list,eval}")
    sub.add_parser("list", help="print the registered tasks and agents")

    ev = sub.add_parser(
        "eval", help="evaluate an agent on tasks (headless), writing results and videos",
        description="Run episodes 0..N-1 of each task with seeds derived from (--seed, task, "
        "episode); write results.json, results.md, success.png and one mp4 per episode.",
    )
    ev.add_argument("--task", required=True,
                    help="task name, or several separated by commas (see `sandbox list`)")
    ev.add_argument("--agent", default="oracle", help="agent name (default: oracle)")
    ev.add_argument("--episodes", type=_positive_int, default=50,
                    help="episodes per task (default: 50)")
    ev.add_argument("--seed", type=_non_negative_int, default=0, help="base seed (default: 0)")
    ev.add_argument("--out", type=Path, required=True, help="output folder (created if needed)")
    ev.add_argument("--workers", type=_positive_int, default=1,
                    help="worker processes (spawned; default: 1 = this process)")
    ev.add_argument("--max-steps", type=_positive_int, default=200,
                    help="step budget per episode (default: 200)")
    ev.add_argument("--image-size", type=_image_size, default=TASK_DEFAULT, metavar="HxW",
                    help="observation image size, also the video size (default: the task's "
                    "own, 180x320 for LanguageTable, 336x336 for CLIPort); 'none' leaves the "
                    "image out of observations")
    ev.add_argument("--no-video", action="store_true", help="do not write episode videos")
    ev.add_argument("--caption", action="store_true",
                    help="add the instruction as a caption band under the videos")
    ev.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def _list() -> int:
    from sandbox.registry import agent_names, tasks

    table = tasks()
    width = max((len(n) for n in table), default=0)
    print("tasks:")
    for name in sorted(table):
        print(f"  {name:<{width}}  {table[name].description}".rstrip())
    print("agents:")
    for name in agent_names():
        print(f"  {name}" + ("  (the task's scripted oracle)" if name == "oracle" else ""))
    return 0


def _eval(args: argparse.Namespace, argv: Sequence[str], parser: argparse.ArgumentParser) -> int:
    from sandbox.evaluate import (AgentBuildError, EvalConfig, EvalConfigError, check_config,
                                  evaluate, parse_tasks)

    config = EvalConfig(
        tasks=parse_tasks(args.task), out=args.out, agent=args.agent, episodes=args.episodes,
        seed=args.seed, workers=args.workers, max_steps=args.max_steps,
        image_size=args.image_size, video=not args.no_video, caption=args.caption,
        progress=not args.no_progress, argv=tuple(argv),
    )
    try:
        check_config(config)
    except (UnknownNameError, EvalConfigError) as e:
        parser.exit(2, f"sandbox eval: error: {e}\n")
    try:
        results = evaluate(config)
    except AgentBuildError as e:
        parser.exit(1, f"sandbox eval: error: {e}\n")
    agg = results["aggregated"]
    low, high = agg["wilson_95"]
    print(f"{agg['successes']}/{agg['episodes']} episodes succeeded "
          f"({100 * agg['success_rate']:.1f}%, 95% CI {100 * low:.1f}-{100 * high:.1f}%) "
          f"in {agg['eval_s']:.1f} s; results in {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        try:
            return _list()
        except BrokenPipeError:  # e.g. `sandbox list | head`
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (flushed at exit)
            return 0
    return _eval(args, argv, parser)


if __name__ == "__main__":
    sys.exit(main())
