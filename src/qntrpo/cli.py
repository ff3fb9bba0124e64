"""The ``qntrpo`` command: train, evaluate, plot, sweep, report.

Every problem with the user's input is reported as one line on stderr with exit status 2, before any
environment is built or anything is written.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from .algos import CONFIGS, REGISTRY
from .errors import CheckpointError, ConfigError, SamplerError, WriteError, flag
from .policy.envs import env_directory
from .settings.config import CommonConfig, check_seed, parse_int

if TYPE_CHECKING:
    from rich.progress import Progress


MAX_TORCH_THREADS = 1024  # torch takes more, then OpenMP fails to start them (out of memory at 10⁵) or overflows
MODEL_HELP = "a run directory (model.pt, else its newest checkpoint), a folder of qntrpo export, or a .pt file"
ENV_HELP = (
    "the model's environment id, to allow importing its module: a model trained on a module:EnvId id "
    "(e.g. my_package.envs:MyEnv-v0) loads only when it is named, as an id read from a file never imports a "
    "module; registered ids need none"
)


class UsageError(Exception):
    pass


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``qntrpo train: error: ... (see --help)``) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        if message.endswith("expected one argument"):
            option = message.split()[1].rstrip(":")
            message += f"; a value that starts with '-' needs the = form, e.g. {option}=-1"
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def _hyperparameter_fields() -> list:
    """(field, config class) of every hyperparameter, each once: the shared ones, then each algorithm's own
    in registry order (a field two algorithms share, such as ``max_kl``, is listed with the first)."""
    seen: dict[str, Any] = {}
    classes: list[type[CommonConfig]] = [CommonConfig, *CONFIGS.values()]
    for cls in classes:
        for f in fields(cls):
            seen.setdefault(f.name, (f, cls))
    return list(seen.values())


INTEGER = re.compile(r"[+-]?[0-9]+(?:_[0-9]+)*")  # digits, as Python writes an integer (100_000)
SCIENTIFIC = re.compile(r"\+?[0-9]+(?:\.[0-9]+)?[eE]\+?[0-9]+")  # 1e6, 2.5e5: a count written as a power of ten


def _seed_text(text: str) -> str:
    """argparse's type of a seed: an integer in digits. ``1e3`` and ``1.0`` are floats' spellings, not the
    exact integer a seed is; the range is checked where the seed is read."""
    if not INTEGER.fullmatch(text.strip()):
        raise argparse.ArgumentTypeError(f"a seed is an integer written in digits, e.g. 1000, got {text!r}")
    return text


def _count_text(text: str) -> str:
    """argparse's type of a count (steps, episodes, frames, workers, retries): an integer in digits or in
    scientific notation (1e6); a decimal such as ``1.0`` is refused; the range is checked where it is read."""
    if not (INTEGER.fullmatch(text.strip()) or SCIENTIFIC.fullmatch(text.strip())):
        raise argparse.ArgumentTypeError(f"must be an integer, e.g. 1000 or 1e6, got {text!r}")
    return text


def build_parser() -> Parser:
    parser = Parser(
        prog="qntrpo", description="Quasi-Newton Trust Region Policy Optimization (and TRPO) for Gymnasium."
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    train = sub.add_parser(
        "train",
        help="train a policy and write a run directory",
        description="Train with one of qntrpo's algorithms (--algo); writes config.json, progress.csv, "
        "checkpoints/ and model.pt to --out.",
    )
    train.add_argument("--env", required=True, help="Gymnasium environment id, e.g. Hopper-v5")
    train.add_argument("--algo", default="qntrpo", choices=sorted(CONFIGS), help="policy-step solver (default qntrpo)")
    train.add_argument(
        "--total-steps", required=True, type=_count_text, help="environment steps to train for (whole iterations)"
    )
    train.add_argument("--seed", default="0", type=_seed_text, help="random seed (default 0)")
    train.add_argument("--out", required=True, help="run directory to create")
    train.add_argument(
        "--label", default=None, help="name of this variant in plots and reports (default: the algorithm)"
    )
    train.add_argument(
        "--preset",
        default=None,
        metavar="NAME",
        help="a named bundle of settings, overridden by the flags given: default, paper or zoo "
        "(`qntrpo presets` lists their values)",
    )
    train.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    train.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    train.add_argument("--no-progress", action="store_true", help="no progress bar; one log line per iteration")
    train.add_argument(
        "--tensorboard",
        default=None,
        metavar="DIR",
        help="also log every progress column to TensorBoard, under DIR/<env>/<label>/seed-<s> "
        "(needs the tensorboard extra)",
    )
    train.add_argument(
        "--torch-threads",
        default="1",
        type=_count_text,
        help="intra-op threads for torch, at most 1024 (default 1: the networks are "
        "small, and more threads than free cores slows every small operation)",
    )
    groups = {CommonConfig: train.add_argument_group("hyperparameters (every algorithm)")}
    for name, algorithm in REGISTRY.items():
        groups[algorithm.config] = train.add_argument_group(f"{algorithm.title} step (--algo {name})")
    for f, cls in _hyperparameter_fields():
        default = ",".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
        owners = [name for name, c in CONFIGS.items() if f.name in c.field_names()]
        shared = (
            "; for " + " and ".join(f"--algo {a}" for a in owners)
            if cls is not CommonConfig and len(owners) > 1
            else ""
        )
        groups[cls].add_argument(
            flag(f.name),
            dest=f"hp_{f.name}",
            default=None,
            metavar="X",
            help=f"{f.metadata['help']} (default {default}{shared})",
        )

    evaluate = sub.add_parser(
        "evaluate",
        help="deterministic evaluation of a trained run",
        description="Run the deterministic policy (mean action / most likely action) of a run directory.",
    )
    evaluate.add_argument("run_dir", help=MODEL_HELP)
    evaluate.add_argument("--episodes", default="10", type=_count_text, help="number of episodes (default 10)")
    evaluate.add_argument(
        "--seed",
        default=None,
        type=_seed_text,
        help="seed of the evaluation episodes (default: the run's seed + 1000003)",
    )
    evaluate.add_argument("--json", action="store_true", help="print one JSON object")
    evaluate.add_argument("--env", default=None, metavar="ENV", help=ENV_HELP)

    record = sub.add_parser(
        "record",
        help="a video of the deterministic policy of a trained run",
        description="Film the episodes `qntrpo evaluate` scores (same policy, same seeds) into an .mp4 file. "
        "Needs the video extra; MuJoCo renders headless with MUJOCO_GL=egl (chosen when no display is set).",
    )
    record.add_argument("run_dir", help=MODEL_HELP)
    record.add_argument("--out", required=True, help="the video to write, FILE.mp4")
    record.add_argument(
        "--episodes", default="1", type=_count_text, help="number of episodes, one after the other (default 1)"
    )
    record.add_argument(
        "--seed",
        default=None,
        type=_seed_text,
        help="seed of the first episode (default: the run's seed + 1000003, as evaluate)",
    )
    record.add_argument(
        "--fps", default=None, type=_count_text, help="frames per second (default: the environment's render_fps)"
    )
    record.add_argument("--env", default=None, metavar="ENV", help=ENV_HELP)

    sub.add_parser(
        "zoo",
        help="rl-baselines3-zoo's train or enjoy with QNTRPO added (qntrpo zoo train --algo qntrpo --env ENV ...)",
        add_help=False,
    )

    export = sub.add_parser(
        "export",
        help="a self-contained model folder for sharing (model, card, curve, evaluation, video)",
        description="Write a model folder: model.pt without the run's env states, config.json, progress.csv, "
        "learning-curve.png, eval.json, video.mp4 (if this machine renders) and a Hugging Face model card "
        "README.md. QNTRPO.load, qntrpo evaluate and qntrpo record accept the folder.",
    )
    export.add_argument("run_dir", help="a run directory (uses model.pt, else the newest checkpoint)")
    export.add_argument("--out", required=True, help="the folder to create (new or empty)")
    export.add_argument(
        "--episodes", default="10", type=_count_text, help="evaluation episodes for the card (default 10)"
    )
    export.add_argument("--no-video", action="store_true", help="leave the video out")
    export.add_argument("--env", default=None, metavar="ENV", help=ENV_HELP)

    sweep = sub.add_parser(
        "sweep",
        help="run a grid of training runs from a YAML spec",
        description="Run envs × algos × seeds (× overrides) from SPEC into DIR/<env>/<label>/seed-<s>/. "
        "Rerunning skips finished runs, resumes unfinished ones and extends finished ones whose total_steps grew.",
    )
    sweep.add_argument("spec", help="YAML spec (see experiments/1m.yaml)")
    sweep.add_argument("--out", required=True, help="sweep directory")
    sweep.add_argument(
        "--workers", default=None, type=_count_text, help="concurrent runs on the local pool (default: number of cores)"
    )
    sweep.add_argument(
        "--ray", default=None, metavar="ADDRESS", help="run on an existing Ray cluster ('auto' or host:port)"
    )
    sweep.add_argument(
        "--retries",
        default="2",
        type=_count_text,
        help="retries of a run whose process dies, from its checkpoint (default 2)",
    )
    sweep.add_argument(
        "--report", default=None, metavar="REPORT_DIR", help="write the report there when the sweep ends"
    )
    sweep.add_argument(
        "--until",
        default=None,
        type=_count_text,
        metavar="STEPS",
        help="one stage of a long sweep: train every run to STEPS env steps, or to its own total_steps if "
        "fewer (whole iterations, as --total-steps); a later sweep with a larger --until, or none, extends "
        "them from their final checkpoints",
    )
    sweep.add_argument(
        "--env",
        action="append",
        default=None,
        metavar="ENV",
        help="run only this env's cells of the spec (repeatable): one stage of a benchmark, task by task",
    )

    report = sub.add_parser(
        "report",
        help="figures and tables of a sweep directory",
        description="Learning curves per env (mean ± std over seeds) and a Markdown table: final "
        "deterministic return, return at budgets, AUC, steps to threshold, wall time.",
    )
    report.add_argument("sweep_dir", help="a sweep directory")
    report.add_argument("--out", required=True, help="report directory (report.md, metrics.json, <env>.png)")
    report.add_argument(
        "--spec",
        default=None,
        help="spec with budgets/thresholds/eval_episodes, whose runs alone are reported "
        "(default: DIR/spec.yaml, every run)",
    )
    report.add_argument(
        "--env",
        action="append",
        default=None,
        metavar="ENV",
        help="an env id of the runs whose module may be imported to evaluate them (repeatable): runs of a "
        "module:EnvId id without an eval.json are evaluated only when it is named, as an id read from a file "
        "never imports a module; registered ids need none",
    )

    pack = sub.add_parser(
        "pack",
        help="pack a sweep directory into a compact archive (configs, progress, evaluations, final states)",
        description="Write a .tar.gz that `qntrpo unpack` turns back into a sweep directory that `qntrpo report` "
        "reads and `qntrpo sweep` resumes or extends; intermediate checkpoints and logs are left out.",
    )
    pack.add_argument("sweep_dir", help="a sweep directory")
    pack.add_argument("--out", required=True, help="archive to write, e.g. docs/results/parity/runs.tar.gz")
    pack.add_argument(
        "--final",
        action="store_true",
        help="an experiment that has ended: each run's final policy without its training state (the critic's "
        "optimizer, the envs' states), about half the size; it reports and evaluates, and is not extended",
    )
    unpack = sub.add_parser(
        "unpack",
        help="unpack a sweep archive into a new directory",
        description="Check every member of an archive made by `qntrpo pack` against its manifest, then write the "
        "sweep directory tree; a damaged archive is refused before anything is written.",
    )
    unpack.add_argument("archive", help="an archive made by qntrpo pack")
    unpack.add_argument("--out", required=True, help="directory to create (new or empty)")

    sub.add_parser(
        "presets",
        help="the named bundles of settings --preset takes, with their values",
        description="Print every preset and the values it sets; flags given to `qntrpo train` override them.",
    )

    plot = sub.add_parser(
        "plot",
        help="learning curves of one or more runs",
        description="Return vs environment steps; runs grouped by algorithm (mean ± std across seeds), "
        "one panel per env.",
    )
    plot.add_argument("run_dirs", nargs="+", help="run directories")
    plot.add_argument(
        "--out", required=True, help="the figure file, in the format its extension names (.png, .pdf, .svg, ...)"
    )
    plot.add_argument("--title", default=None, help="figure title")
    return parser


def _train(args: argparse.Namespace) -> int:
    import torch

    from .integrations.tensorboard import TensorBoardLogger, check_tensorboard, run_log_dir
    from .policy.envs import check_env_id
    from .run import execute_run, prepare_run
    from .settings.presets import resolve
    from .sweeps.spec import check_name

    total_steps = parse_int("total_steps", args.total_steps, 1)
    seed = check_seed(parse_int("seed", args.seed, 0))  # at most 64 bits, before any work
    if args.label is not None:  # a name in reports and in TensorBoard's log path, never a path
        check_name(args.label, "--label")
    threads = parse_int(
        "torch_threads", args.torch_threads, 1, MAX_TORCH_THREADS, "more threads than cores only slow torch down"
    )
    torch.set_num_threads(threads)
    given = {k[3:]: v for k, v in vars(args).items() if k.startswith("hp_") and v is not None}
    config_class = CONFIGS[args.algo]
    for name in given:
        if name not in config_class.field_names():
            owners = [a for a, c in CONFIGS.items() if name in c.field_names()]
            raise ConfigError(
                f"{name} applies to algo {' or '.join(owners)} only: remove it or use algo {owners[0]}", (name, "algo")
            )
    # The command line's boundary: the flags become one validated config, the object the engine receives.
    config = config_class.from_dict(resolve(args.preset, args.algo, args.env, given))
    check_env_id(args.env)
    if args.tensorboard is not None:  # the run's own event directory, checked before the run directory is made
        from .run import RunDirectory

        label = args.label or args.algo
        if args.resume and RunDirectory(args.out).config_path.exists():  # a resumed run logs under its label
            label = RunDirectory(args.out).read_config().get("label") or label
        check_tensorboard(args.tensorboard, run_log_dir(args.tensorboard, env_directory(args.env), label, seed))
    agent, run, rows = prepare_run(
        args.out,
        config,
        args.env,
        seed,
        total_steps,
        overwrite=args.overwrite,
        resume=args.resume,
        command=sys.argv,
        label=args.label,
        preset=args.preset,
    )
    callbacks: list[Callable[[dict[str, Any]], None]] = []
    board = None
    if args.tensorboard is not None:
        saved = run.read_config()
        settings = {k: v for k, v in saved.items() if k not in ("hyperparameters", "versions", "machines", "command")}
        board = TensorBoardLogger(
            run_log_dir(args.tensorboard, env_directory(args.env), saved["label"], seed),
            {**settings, **saved["hyperparameters"]},
            resumed_at=agent.env_steps if rows else None,
        )
        callbacks.append(board)
    try:
        with _Reporter(total_steps, agent.env_steps, args.algo, args.no_progress) as report:
            callbacks.append(report)

            def on_row(row: dict[str, Any]) -> None:
                for callback in callbacks:
                    callback(row)

            rows = execute_run(agent, run, rows, total_steps, callback=on_row)
    finally:
        if board is not None:
            board.close()
    last = rows[-1] if rows else {}
    print(
        f"trained {args.algo} on {args.env} for {agent.env_steps} steps ({agent.iteration} iterations); "
        f"last batch return {last.get('return_mean', math.nan):.1f}; run directory {run.path}"
    )
    return 0


class _Reporter:
    """A rich progress bar (steps, return, KL, δ), or one plain line per iteration."""

    def __init__(self, total: int, done: int, algo: str, plain: bool):
        self.total, self.done, self.algo = total, done, algo
        self.plain = plain or not sys.stderr.isatty()
        self.progress: Progress | None = None

    def __enter__(self) -> _Reporter:
        if not self.plain:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[stats]}"),
                TimeRemainingColumn(),
                transient=False,
            )
            self.progress.start()
            self.task = self.progress.add_task(self.algo, total=self.total, completed=self.done, stats="")
        return self

    def __call__(self, row: dict[str, Any]) -> None:
        stats = f"return {row['return_mean']:8.1f}  KL {row['kl']:.4f}"
        if "final_radius" in row:
            stats += f"  δ {row['final_radius']:.3g}"
        if self.progress is not None:
            self.progress.update(self.task, completed=min(row["env_steps"], self.total), stats=stats)
        else:
            print(
                f"iter {row['iteration']:4d}  steps {row['env_steps']:8d}  {stats}  time {row['time_total']:.2f}s",
                file=sys.stderr,
                flush=True,
            )

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.stop()


def _evaluate(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from .engine.agent import PolicyOptimizer

    torch.set_num_threads(1)
    episodes = parse_int("episodes", args.episodes, 1)
    seed = None if args.seed is None else parse_int("seed", args.seed, 0)
    path = _model_path(args.run_dir)
    agent = PolicyOptimizer.load(path, env=args.env)  # the file's env id imports a module only if named
    returns = agent.evaluate(episodes, seed=seed)
    result = {
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "episodes": episodes,
        "returns": returns,
        "env_id": agent.env_id,
        "algo": agent.algo,
        "env_steps": agent.env_steps,
        "model": str(path),
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"{agent.algo} on {agent.env_id} after {agent.env_steps} steps: "
            f"return {result['mean_return']:.1f} ± {result['std_return']:.1f} over {episodes} episodes"
        )
    return 0


def _model_path(given: str) -> Path:
    """The model file of a run directory (model.pt, else its newest checkpoint), or ``given`` itself."""
    from .run import RunDirectory

    path = Path(given)
    return RunDirectory(path).latest_model_path() if path.is_dir() else path


def _record(args: argparse.Namespace) -> int:
    import torch

    from .engine.agent import PolicyOptimizer
    from .integrations.record import record

    torch.set_num_threads(1)
    episodes = parse_int("episodes", args.episodes, 1)
    seed = None if args.seed is None else parse_int("seed", args.seed, 0)
    fps = None if args.fps is None else parse_int("fps", args.fps, 1)
    agent = PolicyOptimizer.load(_model_path(args.run_dir), env=args.env)  # as evaluate
    video = record(agent, args.out, episodes, seed, fps)  # checks the output and GL before any episode
    returns = ", ".join(f"{r:.1f}" for r in video.returns)
    size = f"{video.width}×{video.height}"
    print(f"wrote {video.path}: {video.frames} frames of {size} at {video.fps:g} fps; returns {returns}")
    return 0


def _export(args: argparse.Namespace) -> int:
    import torch

    from .export import export

    torch.set_num_threads(1)
    episodes = parse_int("episodes", args.episodes, 1)
    done = export(args.run_dir, args.out, episodes, video=not args.no_video, env=args.env)
    video = "with" if done.video else "without"
    print(
        f"wrote {done.path}: return {done.mean_return:.1f} ± {done.std_return:.1f} over {done.episodes} "
        f"episodes, {video} a video"
    )
    return 0


def _sweep(args: argparse.Namespace) -> int:
    import dataclasses
    import os

    from .io import atomic_write_text, check_writable_directory, exclusive, remove_stale_temporaries
    from .sweeps.spec import load_spec
    from .sweeps.sweep import check_existing, run_local, run_ray, summarize

    spec = load_spec(args.spec)
    if args.env:  # a stage: some of the spec's tasks
        listed = list(dict.fromkeys(c.env for c in spec.cells))
        unknown = [e for e in args.env if e not in listed]
        if unknown:
            raise ConfigError(
                f"--env {', '.join(unknown)}: not a task of {args.spec}; it has {', '.join(listed)}", ("env",)
            )
        spec.cells = [c for c in spec.cells if c.env in args.env]
    if args.until is not None:  # a stage: every cell to at most --until steps, extended by the next stage
        until = parse_int("until", args.until, 1)
        spec.cells = [dataclasses.replace(c, total_steps=min(c.total_steps, until)) for c in spec.cells]
    if spec.cells[0].tensorboard is not None:
        from .integrations.tensorboard import check_tensorboard

        check_tensorboard(spec.cells[0].tensorboard)
    workers = parse_int("workers", args.workers, 1) if args.workers is not None else (os.cpu_count() or 1)
    retries = parse_int("retries", args.retries, 0)
    root = Path(args.out).resolve()
    if args.report and Path(args.report).exists() and not Path(args.report).is_dir():  # not after the sweep
        raise ConfigError(f"report {args.report} is a file, not a directory: choose another report", ("report",))
    check_existing(spec.cells, root)
    check_writable_directory(root, "sweep directory")
    root.mkdir(parents=True, exist_ok=True)
    with exclusive(root / ".sweep.lock"):  # sweeps of other cells into the same DIR may run side by side
        remove_stale_temporaries(root)  # of a sweep killed while writing its spec
        atomic_write_text(root / "spec.yaml", Path(args.spec).read_text())
        for parent in {c.path(root).parent for c in spec.cells}:  # shared by runs that start side by side
            parent.mkdir(parents=True, exist_ok=True)

    def done(outcome) -> None:
        c = outcome.cell
        print(f"{outcome.status:7s} {c.env}/{c.label}/seed-{c.seed} (attempts {outcome.attempts})", flush=True)

    print(
        f"sweep: {len(spec.cells)} runs into {root} on "
        f"{'Ray at ' + args.ray if args.ray else f'{workers} local workers'}",
        flush=True,
    )
    outcomes = (
        run_ray(spec, root, args.ray, retries, done) if args.ray else run_local(spec, root, workers, retries, done)
    )
    counts = summarize(outcomes)
    print("sweep finished: " + ", ".join(f"{n} {k}" for k, n in sorted(counts.items())))
    if args.report:
        from .sweeps.report import build_report

        stage = "".join(f" --env {env}" for env in args.env or []) + (f" --until {args.until}" if args.until else "")
        command = f"qntrpo sweep {args.spec} --out {args.out}{stage} --report {args.report}"
        written = build_report(
            root,
            args.report,
            spec.budgets,
            spec.thresholds,
            spec.eval_episodes,
            command,
            spec.run_keys(),
            Path(args.spec).stem,
        )
        print(f"wrote {written}")
    return 1 if counts.get("failed") else 0


def _report(args: argparse.Namespace) -> int:
    from .sweeps.report import build_report
    from .sweeps.spec import load_spec

    spec_path = Path(args.spec) if args.spec else Path(args.sweep_dir) / "spec.yaml"
    cells, title = None, None
    if spec_path.exists():
        spec = load_spec(spec_path, to_run=False)  # read, never run: its env modules are not imported
        budgets, thresholds, episodes = spec.budgets, spec.thresholds, spec.eval_episodes
        if args.spec:  # the spec's runs only: the directory may hold those of other specs
            cells, title = spec.run_keys(), spec_path.stem
    else:
        budgets, thresholds, episodes = None, None, 10
    command = f"qntrpo report {args.sweep_dir} --out {args.out}" + (f" --spec {args.spec}" if args.spec else "")
    command += "".join(f" --env {env}" for env in args.env or [])
    envs = args.env or []  # the env ids whose modules the evaluations may import: those named here
    written = build_report(args.sweep_dir, args.out, budgets, thresholds, episodes, command, cells, title, envs)
    print(f"wrote {written}")
    return 0


def _pack(args: argparse.Namespace) -> int:
    from .sweeps.archive import pack

    held = pack(args.sweep_dir, args.out, final=args.final)
    print(
        f"wrote {args.out}: {held['runs']} runs, {held['bytes'] / 1e6:.2f} MB "
        f"({held['bytes_per_run'] / 1e3:.0f} kB per run)"
    )
    return 0


def _unpack(args: argparse.Namespace) -> int:
    from .sweeps.archive import unpack

    held = unpack(args.archive, args.out)
    print(f"unpacked {held['runs']} runs into {args.out}")
    return 0


def _presets(args: argparse.Namespace) -> int:
    from .settings.presets import describe

    print(describe())
    return 0


def _plot(args: argparse.Namespace) -> int:
    from .sweeps.plot import plot_runs

    plot_runs(args.run_dirs, args.out, title=args.title)
    print(f"wrote {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] == ["zoo"]:  # the zoo's own command line, parsed by the zoo
            from .integrations.zoo import main as zoo

            return zoo(argv[1:])
        args = parser.parse_args(argv)
        commands = {
            "train": _train,
            "evaluate": _evaluate,
            "record": _record,
            "export": _export,
            "plot": _plot,
            "sweep": _sweep,
            "report": _report,
            "presets": _presets,
            "pack": _pack,
            "unpack": _unpack,
        }
        return commands[args.command](args)
    except UsageError as exc:
        print(str(exc), file=sys.stderr)
    except ConfigError as exc:
        print(f"qntrpo: error: {exc.for_cli()}", file=sys.stderr)
    except CheckpointError as exc:
        print(f"qntrpo: error: {exc}", file=sys.stderr)
    except WriteError as exc:
        print(
            f"qntrpo: error: {exc}; everything written before is intact (continue with --resume once the "
            f"disk has room or the place is writable again)",
            file=sys.stderr,
        )
        return 1
    except SamplerError as exc:
        print(
            f"qntrpo: error: {exc}; the run directory keeps everything up to its last checkpoint "
            f"(continue with --resume once the environment is fixed)",
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt:
        print(
            "qntrpo: interrupted; the run directory holds everything up to the last checkpoint "
            "(continue with --resume)",
            file=sys.stderr,
        )
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
