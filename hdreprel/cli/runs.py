"""The commands on a run: ``train``, ``eval`` and ``explain``."""

from __future__ import annotations

import argparse
import signal
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from hdreprel.cli.common import Commands, add_size_arguments, print_json, resize_asked, size_of
from hdreprel.config import EVAL_SEED_BASE, TrainConfig, flag_names, transfer_config
from hdreprel.config_checks import SEED_LIMIT, check_seeds
from hdreprel.errors import CheckpointError
from hdreprel.train_flags import add_config_arguments, config_from_arguments


def add_train_command(sub: Commands) -> None:
    """``hdreprel train``: one run, with every flag of its config."""
    train = sub.add_parser("train", help="train an agent (HDRePReL or the DQN baseline)")
    train.add_argument("--out", type=_run_folder, required=True, help="the run folder")
    train.add_argument(
        "--restart",
        action="store_true",
        help="move the run in --out aside (to --out.old-<time>) and start a new one there",
    )
    train.add_argument(
        "--resume",
        action="store_true",
        help="continue the interrupted run in --out (only --steps may change)",
    )
    train.add_argument(
        "--from",
        dest="transfer",
        type=Path,
        metavar="RUN",
        help="start from the networks of RUN (+T; fresh replay buffers, and exploration "
        "goes on from RUN's final epsilon unless --epsilon-start is given)",
    )
    train.add_argument("--quiet", action="store_true", help="no progress line")
    add_config_arguments(train)


def add_eval_command(sub: Commands) -> None:
    """``hdreprel eval``: a run's greedy policy, on its own task or resized."""
    evaluate = sub.add_parser("eval", help="evaluate a run's greedy policy")
    evaluate.add_argument("run", type=Path, help="a run folder")
    add_size_arguments(evaluate, " (zero-shot generalization)")
    evaluate.add_argument(
        "--episodes", type=int, default=100,
        help=f"episodes (default 100, at most {MAX_EPISODES:,}: each has its environment)",
    )  # fmt: skip
    evaluate.add_argument(
        "--checkpoint",
        default="latest",
        help="whose networks: latest (default), best (the run's best greedy evaluation: "
        "success, then return) or step_<N>",
    )
    evaluate.add_argument(
        "--mask-noops",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="greedy actions only among those that change the state (default: as the run "
        "was trained, its config's mask_noops)",
    )
    evaluate.add_argument(
        "--seed",
        type=int,
        default=EVAL_SEED_BASE,
        help=f"first evaluation seed (default {EVAL_SEED_BASE})",
    )
    evaluate.add_argument("--json", action="store_true", help="print JSON")


MAX_EPISODES = 10_000
"""The most ``eval --episodes``: eval makes an environment for each episode before the first
step, and ten thousand greedy episodes take minutes already."""


def add_explain_command(sub: Commands) -> None:
    """``hdreprel explain``: one greedy episode traced, or the networks probed."""
    explain = sub.add_parser(
        "explain",
        help="trace one greedy episode of a run: plan, option, abstract input, latent reading, "
        "Q-values, replans (or --probe its networks on fresh maps)",
    )
    explain.add_argument("run", type=Path, help="a run folder")
    explain.add_argument(
        "--checkpoint", default="latest", help="whose networks: latest (default), best, step_<N>"
    )
    explain.add_argument(
        "--seed",
        type=int,
        default=EVAL_SEED_BASE,
        help=f"the episode's reset seed; with --probe the first map's (default {EVAL_SEED_BASE}, "
        "the first evaluation episode)",
    )
    add_size_arguments(explain)
    explain.add_argument("--steps", type=int, help="trace at most this many steps")
    explain.add_argument(
        "--json",
        action="store_true",
        help="JSON lines: a header, one object per step, a footer (with --probe: one object)",
    )
    explain.add_argument(
        "--gif", type=Path, metavar="FILE", help="also write the episode as an animated GIF"
    )
    explain.add_argument(
        "--probe",
        action="store_true",
        help="instead of an episode: the grounding network's accuracy per latent field and "
        "each option's shortest-path agreement, over fresh maps and every cell",
    )
    explain.add_argument("--maps", type=int, default=20, help="--probe: fresh maps (default 20)")


def _run_folder(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("a run folder must be named (it is empty)")
    return Path(text)


def train(args: argparse.Namespace) -> int:
    from hdreprel.runs.folder import RunFolder
    from hdreprel.runs.loop import train

    if args.resume and args.restart:
        raise ValueError("--resume continues a run and --restart starts it again: give one")
    if args.resume:
        if args.transfer is not None:
            raise ValueError("--resume continues a run; it cannot also start --from another")
        folder = RunFolder(args.out)
        if not folder.config_file.exists():
            raise CheckpointError(f"--resume: {args.out} holds no run (no config.json)")
        given = {k for k in flag_names() if k != "steps" and getattr(args, k) is not None}
        if given:
            raise ValueError(
                f"--resume keeps the run's config; only --steps may be given, "
                f"not {', '.join('--' + g.replace('_', '-') for g in sorted(given))}"
            )
        config = config_from_arguments(args, TrainConfig.load(folder.config_file))
    else:
        if args.restart:
            _move_aside(args.out)
        config = config_from_arguments(args)
        source = None if args.transfer is None else args.transfer / "config.json"
        if source is not None and source.exists():  # else train() says there is no run
            given = {k for k in flag_names() if getattr(args, k) is not None}
            config = transfer_config(config, TrainConfig.load(source), given)
    result = train(
        config, args.out, resume=args.resume, transfer=args.transfer, progress=not args.quiet
    )
    print(
        f"final greedy evaluation: return {result.mean_return:.2f}, success "
        f"{result.success_rate:.2f}, length {result.mean_length:.1f} ({args.out})"
    )
    return 0


def _move_aside(folder: Path) -> None:
    """``--restart``: the old run keeps its files, under a new name beside it (never while
    another process trains it)."""
    from hdreprel.runs.folder import RunFolder

    if not folder.exists():
        return
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
    aside = folder.with_name(f"{folder.name}.old-{stamp}")
    with RunFolder(folder).locked():
        folder.rename(aside)
    print(f"hdreprel: moved the old {folder} to {aside}", file=sys.stderr)


def evaluate(args: argparse.Namespace) -> int:
    from hdreprel.runs.evaluate import evaluate
    from hdreprel.runs.resume import load_run

    if not 1 <= args.episodes <= MAX_EPISODES:
        raise ValueError(f"--episodes must be in [1, {MAX_EPISODES:,}], not {args.episodes:,}")
    try:  # seeds --seed + i, one per episode
        check_seeds("--seed", args.seed, args.episodes)
    except ValueError as e:
        largest = SEED_LIMIT - args.episodes
        raise ValueError(
            f"{e}; the largest --seed for --episodes {args.episodes:,} is {largest:,}"
        ) from None
    resize = resize_asked(args)
    try:
        config, agent, envs, step = load_run(args.run, args.episodes, args.checkpoint, resize)
        mask_noops = config.masks_actions if args.mask_noops is None else args.mask_noops
        result = evaluate(agent, envs, seed_base=args.seed, mask_noops=mask_noops)
    except KeyboardInterrupt:
        print("\nhdreprel: eval interrupted; nothing was written", file=sys.stderr)
        return 128 + signal.SIGINT
    for lifted in sorted(agent.untrained):
        print(
            f"hdreprel: note: {lifted} has no network in the checkpoint (it never ran in "
            "training) and acted untrained",
            file=sys.stderr,
        )
    report = {
        "run": str(args.run),
        "domain": config.run.domain,
        "task": config.run.task,
        "agent": config.run.agent,
        **size_of(config.run.domain, resize),
        "checkpoint": args.checkpoint,
        "checkpoint_step": step,
        "mask_noops": mask_noops,
        **result.to_json(),
    }
    if args.json:
        print_json(report)
    else:
        extra = "".join(f", {n} {name}" for name, n in size_of(config.run.domain, resize).items())
        print(
            f"{config.run.agent} on {config.run.domain} task {config.run.task}{extra}, "
            f"{args.checkpoint} networks (step {step}): "
            f"success {result.success_rate:.3f}, return {result.mean_return:.2f}, "
            f"length {result.mean_length:.1f} over {result.episodes} episodes"
            + (
                f"; in {result.no_plan} of them the planner found no plan (counted as failures)"
                if result.no_plan
                else ""
            )
        )
    return 0


def explain(args: argparse.Namespace) -> int:
    from hdreprel.watch import explain

    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be at least 1, not {args.steps}")
    if args.maps < 1:
        raise ValueError(f"--maps must be at least 1, not {args.maps}")
    check_seeds("--seed", args.seed, args.maps if args.probe else 1)  # --probe: one per map
    if args.gif is not None:
        if args.probe:
            raise ValueError("--gif draws an episode; --probe runs none")
        explain.check_writable(args.gif)
    watched = explain.open_run(args.run, args.checkpoint, resize_asked(args))
    if args.probe:
        return _probe(watched, args)
    trace = explain.trace_episode(watched, args.seed, args.steps)
    if args.json:
        for line in trace.to_json_lines():
            print(line)
    else:
        sys.stdout.write(explain.format_trace(trace))
    if args.gif is not None:
        frames = explain.episode_frames(watched, trace)
        explain.write_gif(args.gif, frames, explain.frame_captions(trace))
        print(f"hdreprel: wrote {args.gif} ({len(frames)} frames)", file=sys.stderr)
    return 0


def _probe(watched: Any, args: argparse.Namespace) -> int:
    from hdreprel.watch.probe import probe

    result = probe(watched.agent, watched.env, args.maps, args.seed, watched.config.masks_actions)
    if args.json:
        print_json({"run": str(args.run), "checkpoint": args.checkpoint, **result.to_json()})
        return 0
    run = watched.config.run
    print(
        f"{run.agent} on {run.domain} task {run.task}, "
        f"{args.checkpoint} networks (step {watched.checkpoint_step}), {result.maps} fresh "
        f"maps from seed {result.seed}, the agent put on every cell it can stand on"
    )
    if not result.grounding:
        print("grounding network: none (the run trained without one)")
    for g in result.grounding:
        print(f"  grounding {g.field:<20} accuracy {g.accuracy:.3f} ({g.correct}/{g.pairs})")
    if not result.options:
        print("options: none (the baseline has no plan)")
    for o in result.options:
        share = f"{o.agreement:.3f} ({o.agree}/{o.pairs})" if o.pairs else "never in a plan here"
        print(f"  option {o.option:<12} greedy action on a shortest path to beta: {share}")
    return 0
