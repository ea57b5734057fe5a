"""``sandbox`` command line: ``sandbox list`` and ``sandbox eval`` (also ``python -m sandbox``).

    sandbox eval --task lt-block4-b2b,lt-block8-b2b --agent random --episodes 50 \
        --seed 0 --out runs/random --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from pathlib import Path
from typing import Sequence

from sandbox.atomic import write_text_atomic
from sandbox.episode_runner import AgentBuildError, EpisodeError
from sandbox.eval_config import TASK_DEFAULT
from sandbox.evaluate import EvalConfig, EvalConfigError, check_config, evaluate, parse_tasks
from sandbox.ray_cluster import DEFAULT_RETRIES, RayUnavailableError
from sandbox.output_lock import OutputBusyError, output_lock
from sandbox.perturb import FACTORS, PerturbationError
from sandbox.registry import UnknownNameError, agent_description, agent_names, get_task
from sandbox.registry import tasks as registered_tasks
from sandbox.render import DEFAULT_FRAMING, FRAMINGS
from sandbox.robustness import (
    MergeError,
    merge_results,
    robustness,
    robustness_markdown,
    write_robustness_plot,
)
from sandbox.suites import get_suite, suites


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


def _float(text: str, positive: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 if positive else value >= 0) or value != value:
        raise argparse.ArgumentTypeError(
            f"must be {'positive' if positive else 'non-negative'}, got {text}")
    return value


def _positive_float(text: str) -> float:
    return _float(text, positive=True)


def _non_negative_float(text: str) -> float:
    return _float(text, positive=False)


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
    sub = parser.add_subparsers(dest="command", required=True,
                                metavar="{list,eval,generate,dataset,plot-distances,"
                                        "show-perturbations,robustness}")
    sub.add_parser("list", help="print the registered tasks, agents and suites")

    _add_eval(sub)
    _add_generate(sub)
    ds = sub.add_parser("dataset", help="inspect a generated dataset")
    ds_sub = ds.add_subparsers(dest="dataset_command", required=True, metavar="{info,show}")
    info = ds_sub.add_parser("info", help="counts, tasks, instruction histogram, sizes")
    info.add_argument("path", type=Path)
    show = ds_sub.add_parser("show", help="an episode as mp4 and a contact sheet with masks")
    show.add_argument("path", type=Path)
    show.add_argument("--episode", type=_non_negative_int, default=0)
    show.add_argument("--out", type=Path, default=None,
                      help="output folder (default: PATH/inspect)")

    sp = sub.add_parser(
        "show-perturbations", help="one picture per perturbation factor and level of a task",
        description="Write FACTOR_LEVEL.png for every perturbation factor that applies to the "
        "task at levels 0-3, and sheet.png with them all: the first frame for vision factors, "
        "the frame after --steps oracle steps for physics and control factors.")
    sp.add_argument("--task", required=True, help="task name (see `sandbox list`)")
    sp.add_argument("--out", type=Path, required=True, help="output folder (created if needed)")
    sp.add_argument("--factors", default=None, metavar="F1,F2", help="only these factors")
    sp.add_argument("--seed", type=_non_negative_int, default=0, help="the episode's seed")
    sp.add_argument("--steps", type=_non_negative_int, default=10,
                    help="oracle steps before the picture of a physics or control factor")

    rb = sub.add_parser(
        "robustness", help="one robustness table and plot from several eval runs of an agent",
        description="Merge the results of `sandbox eval` runs of one agent over perturbed tasks "
        "(e.g. the factors of --suite ood run in parts, or on several machines) and write "
        "robustness.md, robustness.png and robustness.json into --out.")
    rb.add_argument("runs", nargs="+", type=Path, metavar="FOLDER", help="an eval run's --out")
    rb.add_argument("--out", type=Path, required=True, help="output folder (created if needed)")

    pd = sub.add_parser(
        "plot-distances", help="how near several eval runs' episodes came to their goals",
        description="The share of episodes whose goal distance came under x, at their closest "
        "and at their end, one curve per `sandbox eval` folder.")
    pd.add_argument("runs", nargs="+", metavar="LABEL=FOLDER", help="an eval run's --out")
    pd.add_argument("--out", type=Path, required=True, help="the PNG to write")
    pd.add_argument("--task", default=None, help="the task, when a run has several")
    pd.add_argument("--threshold", type=float, default=None, metavar="M",
                    help="draw the task's success threshold (m), e.g. 0.05 for block2block")
    pd.add_argument("--title", default="")
    return parser


def _add_eval(sub) -> None:
    ev = sub.add_parser(
        "eval", help="evaluate an agent on tasks (headless), writing results and videos",
        description="Run episodes 0..N-1 of each task with seeds derived from (--seed, task, "
        "episode); write results.json, results.md, success.png and one mp4 per episode.",
    )
    which = ev.add_mutually_exclusive_group(required=True)
    which.add_argument("--task",
                       help="task name, or several separated by commas (see `sandbox list`)")
    which.add_argument("--suite", help="a named grid of tasks with the paper's figures beside "
                       "ours, e.g. paper-control (see `sandbox list`)")
    ev.add_argument("--agent", default="oracle", help="agent name (default: oracle)")
    ev.add_argument("--agent-option", action="append", default=[], metavar="KEY=VALUE",
                    help="an option for the agent's factory (repeatable), e.g. "
                    "sampling_steps=10 for the SlotDiT agents")
    ev.add_argument("--episodes", type=_positive_int, default=None,
                    help="episodes per task (default: 50, or the suite's count)")
    ev.add_argument("--factors", default=None, metavar="F1,F2",
                    help="with a robustness suite (--suite ood): only these perturbation "
                    "factors, beside the unperturbed task (see `sandbox list`)")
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
    ev.add_argument("--framing", choices=FRAMINGS, default=None,
                    help="frames at another aspect than the camera's own: squash resizes its "
                         "full view, crop keeps the centre (default: what the agent's slot "
                         "model was trained on, else squash)")
    ev.add_argument("--no-video", action="store_true", help="do not write episode videos")
    ev.add_argument("--caption", action="store_true",
                    help="add the instruction as a caption band under the videos")
    ev.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    ev.add_argument("--agent-threads", type=_positive_int, default=1, metavar="N",
                    help="threads each episode's agent computes with (torch), the same with "
                    "any --workers so results do not depend on it (default: 1)")
    ev.add_argument("--resume", action="store_true",
                    help="continue an interrupted run in --out (same arguments): keep its "
                    "finished episodes, run the missing ones")
    _add_ray(ev, "episodes run in Ray actors (the agent's weights loaded once per actor)")
    ev.add_argument("--ray-actors", type=_positive_int, default=None, metavar="N",
                    help="with --ray: at most N actors (default: as many as the cluster's "
                    "CPUs and GPUs allow)")


def _add_ray(parser, what: str) -> None:
    """--ray and the resources each Ray task asks for (eval and generate alike)."""
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help=f"run on Ray: {what}; 'local' starts Ray on this machine, 'auto' "
                        f"joins the cluster `ray start` runs here, HOST:PORT a cluster's head "
                        f"(needs the ray extra; docs/ray.md)")
    parser.add_argument("--ray-cpus-per-task", type=_positive_float, default=1.0, metavar="C",
                        help="with --ray: CPUs each task asks for (default: 1)")
    parser.add_argument("--ray-gpus-per-task", type=_non_negative_float, default=0.0,
                        metavar="G", help="with --ray: GPUs each task asks for, e.g. 0.25 for "
                        "agents that sample on a GPU (--agent-option device=cuda; default: 0)")
    parser.add_argument("--ray-retries", type=_non_negative_int, default=DEFAULT_RETRIES,
                        metavar="N", help="with --ray: how often a task whose worker process "
                        f"died is run again (default: {DEFAULT_RETRIES})")


def _add_generate(sub) -> None:
    gen = sub.add_parser(
        "generate", help="generate a dataset of successful oracle episodes (LeRobot v3.0)",
        description="Roll out the task's scripted oracle and keep successful episodes, in "
        "shards that survive interruption: run the same command again to continue.",
    )
    gen.add_argument("--task", required=True, help="task name (see `sandbox list`)")
    gen.add_argument("--episodes", type=_positive_int, required=True,
                     help="successful episodes to keep")
    gen.add_argument("--split", default="train", choices=("train", "val", "test"),
                     help="seed stream (and CLIPort colour split); default train")
    gen.add_argument("--out", type=Path, required=True, help="dataset folder")
    gen.add_argument("--image-size", type=_square_or_hw, default=(224, 224), metavar="N|HxW",
                     help="camera frame size (default 224 = 224x224)")
    gen.add_argument("--framing", choices=FRAMINGS, default=DEFAULT_FRAMING,
                     help="frames at another aspect than the camera's own: squash (default) "
                          "resizes its full view, crop keeps the centre at its vertical FOV")
    gen.add_argument("--seed", type=_non_negative_int, default=0, help="base seed (default 0)")
    gen.add_argument("--workers", type=_positive_int, default=1, help="local worker processes")
    _add_ray(gen, "shards run as Ray tasks, writing into --out (a folder every node sees)")
    gen.add_argument("--shard-attempts", type=_positive_int, default=None,
                     help="episodes attempted per shard (the unit of resumption and of work "
                          "per worker; default: from --episodes, 1 to 25, about 16 shards, "
                          "or what the dataset in --out was started with)")
    gen.add_argument("--max-steps", type=_positive_int, default=200)
    gen.add_argument("--prefix-agent", default=None, metavar="AGENT",
                     help="before recording, AGENT (e.g. random) acts for 1..--prefix-steps "
                          "steps (drawn per episode) and the oracle takes over from there: "
                          "episodes that start from states the oracle never visits")
    gen.add_argument("--prefix-steps", type=_non_negative_int, default=0,
                     help="the prefix's most steps (with --prefix-agent)")
    gen.add_argument("--prefix-option", action="append", default=[], metavar="KEY=VALUE",
                     help="an option of the prefix agent, as eval's --agent-option (e.g. "
                          "sampling_steps=10)")
    gen.add_argument("--oracle-option", action="append", default=[], metavar="KEY=VALUE",
                     help="an option of the task's oracle, e.g. speed=original (LanguageTable: "
                          "the original oracle's speed caps; speed=slow: a quarter of the "
                          "default's; default speed=fast)")
    gen.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _square_or_hw(text: str) -> tuple[int, int]:
    """``224`` (square) or ``HxW``."""
    if "x" not in text.lower():
        n = _positive_int(text)
        return (n, n)
    size = _image_size(text)
    if not isinstance(size, tuple):
        raise argparse.ArgumentTypeError(f"expected N or HxW, got {text!r}")
    return size


def _generate(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from sandbox.dataset.generator import (  # video and parquet stack
        GenerateConfig, ShardError, generate)

    try:
        config = GenerateConfig(
            task=args.task, out=args.out, episodes=args.episodes, split=args.split,
            seed=args.seed, image_size=args.image_size, framing=args.framing,
            workers=args.workers, ray=args.ray, ray_cpus_per_task=args.ray_cpus_per_task,
            ray_gpus_per_task=args.ray_gpus_per_task, ray_retries=args.ray_retries,
            shard_attempts=args.shard_attempts, max_steps=args.max_steps,
            prefix_agent=args.prefix_agent, prefix_steps=args.prefix_steps,
            oracle_options=_key_values(args.oracle_option, parser, "generate", "--oracle-option"),
            prefix_options=_key_values(args.prefix_option, parser, "generate", "--prefix-option"),
            progress=not args.no_progress,
        )
        info = generate(config)
    except (UnknownNameError, ValueError) as e:
        parser.exit(2, f"sandbox generate: error: {e}\n")
    except (OutputBusyError, RayUnavailableError) as e:
        parser.exit(1, f"sandbox generate: error: {e}\n")
    except ShardError as e:              # the shards done so far stay; the command resumes
        traceback.print_exception(e)
        parser.exit(1, f"sandbox generate: error: {e}\n")
    report = info["_report"]
    print(f"{report['kept']} episodes ({info['total_frames']} frames) in {args.out}, from "
          f"{report['attempts']} attempts ({report['failed']} failed); "
          f"{report['dataset_mb']:.1f} MB, {report['disk_free_gb']:.1f} GB free")
    return 0


def _dataset(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from sandbox.dataset import inspect  # video and parquet stack, only for this command

    try:
        if args.dataset_command == "info":
            print(inspect.info_text(args.path))
        else:
            for path in inspect.show(args.path, args.episode, args.out):
                print(path)
    except (FileNotFoundError, ValueError, IndexError) as e:
        parser.exit(2, f"sandbox dataset: error: {e}\n")
    return 0


def _plot_distances(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from sandbox.distance_plot import plot_goal_distances  # matplotlib, only for this command

    runs = dict(_key_values(args.runs, parser, "plot-distances", "LABEL=FOLDER"))
    try:
        print(plot_goal_distances(runs, args.out, task=args.task, threshold=args.threshold,
                                  title=args.title))
    except (FileNotFoundError, ValueError) as e:
        parser.exit(2, f"sandbox plot-distances: error: {e}\n")
    return 0


def _list() -> int:
    """Every task with its description and all its tags, every agent and suite with its
    description."""
    table = registered_tasks()
    width = max((len(n) for n in table), default=0)
    print("tasks:")
    for name in sorted(table):
        spec = table[name]
        tags = f"  [{', '.join(spec.tags)}]" if spec.tags else ""
        print(f"  {name:<{width}}  {spec.description}{tags}".rstrip())
    names = agent_names()
    width = max((len(n) for n in names), default=0)
    print("agents:")
    for name in names:
        print(f"  {name:<{width}}  {agent_description(name)}".rstrip())
    width = max(len(n) for n in FACTORS)
    print("perturbation factors (TASK@factor=level, levels 0-3; docs/robustness.md):")
    for name, factor in FACTORS.items():
        print(f"  {name:<{width}}  {factor.doc.kind}: {factor.doc.changes}; levels 1-3: "
              f"{'; '.join(factor.doc.levels)}")
    grids = suites()
    width = max((len(n) for n in grids), default=0)
    print("suites:")
    for name in sorted(grids):
        grid = grids[name]
        print(f"  {name:<{width}}  {grid.description} ({len(grid.tasks)} tasks x "
              f"{grid.episodes} episodes)")
    return 0


def _key_values(items: Sequence[str], parser: argparse.ArgumentParser, command: str,
                flag: str) -> tuple[tuple[str, str], ...]:
    """``KEY=VALUE`` strings as (key, value) pairs; anything else exits with the flag's name."""
    pairs = []
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            parser.exit(2, f"sandbox {command}: error: {flag} wants KEY=VALUE, got {item!r}\n")
        pairs.append((key.strip(), value.strip()))
    return tuple(pairs)


def _eval(args: argparse.Namespace, argv: Sequence[str], parser: argparse.ArgumentParser) -> int:
    options = _key_values(args.agent_option, parser, "eval", "--agent-option")
    try:
        if args.suite:
            suite = get_suite(args.suite)
            tasks, episodes = suite.tasks, args.episodes or suite.episodes
            if args.factors:
                tasks = _with_factors(tasks, args.factors)
        else:
            tasks, episodes = parse_tasks(args.task), args.episodes or 50
    except (UnknownNameError, PerturbationError) as e:
        parser.exit(2, f"sandbox eval: error: {e}\n")
    if args.factors and not args.suite:
        parser.exit(2, "sandbox eval: error: --factors picks factors of a robustness suite "
                    "(--suite ood); for one task name them in it: TASK@factor=level\n")
    config = EvalConfig(
        tasks=tasks, out=args.out, agent=args.agent, episodes=episodes,
        seed=args.seed, workers=args.workers, max_steps=args.max_steps,
        image_size=args.image_size, framing=args.framing, video=not args.no_video,
        caption=args.caption, progress=not args.no_progress, agent_options=options,
        suite=args.suite, agent_threads=args.agent_threads, resume=args.resume,
        ray=args.ray, ray_cpus_per_task=args.ray_cpus_per_task,
        ray_gpus_per_task=args.ray_gpus_per_task, ray_actors=args.ray_actors,
        ray_retries=args.ray_retries, argv=tuple(argv),
    )
    try:
        check_config(config)
    except (UnknownNameError, EvalConfigError) as e:
        parser.exit(2, f"sandbox eval: error: {e}\n")
    try:
        results = evaluate(config)
    except EvalConfigError as e:         # e.g. an unwritable --out, a resume of other settings
        parser.exit(2, f"sandbox eval: error: {e}\n")
    except (AgentBuildError, OutputBusyError, RayUnavailableError) as e:
        parser.exit(1, f"sandbox eval: error: {e}\n")
    except EpisodeError as e:            # the finished episodes' results are written
        traceback.print_exception(e)
        parser.exit(1, f"sandbox eval: error: {e}\n")
    except KeyboardInterrupt:            # the finished episodes' results are written
        return 130
    agg = results["aggregated"]
    low, high = agg["wilson_95"]
    print(f"{agg['successes']}/{agg['episodes']} episodes succeeded "
          f"({100 * agg['success_rate']:.1f}%, 95% CI {100 * low:.1f}-{100 * high:.1f}%) "
          f"in {agg['eval_s']:.1f} s; results in {args.out}")
    return 0


def _show_perturbations(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from sandbox.perturb.sheet import write_sheet  # the picture stack (cv2), for this command

    factors = None if args.factors is None else [
        f.strip() for f in args.factors.split(",") if f.strip()]
    try:
        path = write_sheet(get_task(args.task), args.out, factors, seed=args.seed,
                           steps=args.steps)
    except (UnknownNameError, PerturbationError) as e:
        parser.exit(2, f"sandbox show-perturbations: error: {e}\n")
    print(f"pictures of every factor and level in {args.out}; all of them: {path}")
    return 0


def _robustness(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    runs = {}
    for folder in args.runs:
        path = folder / "results.json"
        try:
            runs[str(folder)] = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            parser.exit(2, f"sandbox robustness: error: {path} cannot be read ({e}); give the "
                           f"--out folder of a finished `sandbox eval` run\n")
    try:
        merged = merge_results(runs)
    except MergeError as e:
        parser.exit(2, f"sandbox robustness: error: {e}\n")
    if robustness(merged) is None:
        parser.exit(2, "sandbox robustness: error: the runs have no perturbed tasks of one "
                       "factor (run `sandbox eval --suite ood`)\n")
    try:
        with output_lock(args.out):
            merged["robustness"] = robustness(merged)
            write_text_atomic(args.out / "robustness.json", json.dumps(merged, indent=1) + "\n")
            write_text_atomic(args.out / "robustness.md", robustness_markdown(merged))
            write_robustness_plot(args.out / "robustness.png", merged)
    except OutputBusyError as e:
        parser.exit(2, f"sandbox robustness: error: {e}\n")
    print(f"robustness of {len(merged['per_task'])} tasks from {len(runs)} runs: "
          f"{args.out / 'robustness.md'}, {args.out / 'robustness.png'}")
    return 0


def _with_factors(tasks: Sequence[str], factors: str) -> tuple[str, ...]:
    """The suite's unperturbed tasks and those perturbed by one of ``factors`` only."""
    wanted = {f.strip() for f in factors.split(",") if f.strip()}
    unknown = sorted(wanted - set(FACTORS))
    if unknown:
        raise PerturbationError(f"unknown perturbation factors {', '.join(unknown)}; valid "
                                f"factors: {', '.join(FACTORS)}")
    kept = tuple(t for t in tasks if not get_task(t).perturb
                 or set(get_task(t).perturb) <= wanted)
    if len(kept) == len([t for t in tasks if not get_task(t).perturb]):
        raise PerturbationError(f"the suite perturbs none of {', '.join(sorted(wanted))}")
    return kept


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
    if args.command == "generate":
        return _generate(args, parser)
    if args.command == "dataset":
        return _dataset(args, parser)
    if args.command == "plot-distances":
        return _plot_distances(args, parser)
    if args.command == "show-perturbations":
        return _show_perturbations(args, parser)
    if args.command == "robustness":
        return _robustness(args, parser)
    return _eval(args, argv, parser)


if __name__ == "__main__":
    sys.exit(main())
