"""The `a3` command. Each subcommand parses its arguments and calls the library; logic lives there.

A mistake in what was given (a flag, a name, a value, a file) ends in one line on stderr,
`a3: error: …`, and exit status 2; `a3 --debug COMMAND …` shows the traceback instead. Anything
else (a bug) keeps its traceback.

The commands that compile (demo, collect, train, eval) keep their compiled programs in JAX's
persistent cache (`a3_jax.compile_cache`: `$A3_JAX_CACHE`, else `~/.cache/a3_jax/jax`), so a rerun
skips most of its start-up; `a3 --no-compile-cache COMMAND …` turns it off. Nothing heavy is
imported before a command runs, so `a3 --help` is quick.
"""

import argparse
import os
import pathlib
import sys
import threading

from a3_jax import compile_cache
from a3_jax.task_names import METAWORLD_PREFIX, MT10_NAME
from a3_jax.task_names import NAMES as TASK_NAMES
from a3_jax.xla_flags import set_cpu_flags, set_deterministic

PACKAGE = pathlib.Path(__file__).resolve().parent
USAGE_STATUS = 2  # argparse's exit status for a bad command line; every `a3: error:` uses it
FILE_ERRORS = (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError,
               PermissionError)


class UsageError(Exception):
    """A bad command line found by the CLI itself (argparse's errors become these too)."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors raised as `UsageError`, so they print as one line like the rest."""

    def error(self, message):
        raise UsageError(f"{message} (see `{self.prog} --help`)")


def _positive(text: str) -> int:
    """argparse type of a size (steps, episodes, batch size, environments): an int ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1, got {value}")
    return value


def _count(text: str) -> int:
    """argparse type of a number of control steps that may be none: an int ≥ 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer ≥ 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {value}")
    return value


def _non_negative(text: str) -> float:
    """argparse type of a noise level: a float ≥ 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {value}")
    return value


def _raised_in_package(error: BaseException) -> bool:
    """Whether the innermost frame of `error`'s traceback is a3_jax's own code."""
    tb = error.__traceback__
    if tb is None:
        return False
    while tb.tb_next is not None:
        tb = tb.tb_next
    return pathlib.Path(tb.tb_frame.f_code.co_filename).resolve().is_relative_to(PACKAGE)


def user_error(error: BaseException) -> bool:
    """Whether `error` is a mistake in the user's input (one line) rather than a bug (traceback).

    Usage errors and file errors (a missing, existing or unreadable path) always are. A ValueError
    or a3_jax's CheckpointError is when a3_jax raised it, checking an input; one raised inside a
    dependency (JAX, NumPy, orbax) is a bug in how a3_jax called it and keeps its traceback.
    """
    if isinstance(error, (UsageError, *FILE_ERRORS)):
        return True
    serialization = sys.modules.get("a3_jax.models.serialization")  # loaded if the error is its
    checked = (ValueError, *([serialization.CheckpointError] if serialization else []))
    return isinstance(error, tuple(checked)) and _raised_in_package(error)


def error_line(error: BaseException) -> str:
    """`a3: error: …`: the error's message on one line (a file error as `PATH: reason`)."""
    if isinstance(error, OSError) and error.filename is not None and error.strerror:
        message = f"{error.filename}: {error.strerror}"
    else:
        message = str(error) or type(error).__name__
    return "a3: error: " + " ".join(message.split())


def _collect(args: argparse.Namespace) -> int:
    if args.task == MT10_NAME or args.task.startswith(METAWORLD_PREFIX):
        return _collect_metaworld(args)
    if args.workers is not None or args.envs is not None or args.post_success_steps is not None:
        raise UsageError("a3 collect: --workers, --envs and --post-success-steps are for MetaWorld "
                         "tasks (metaworld/NAME, mt10)")
    from a3_jax import data, envs  # noqa: PLC0415  (keep `a3 --help` fast)
    from a3_jax.envs import experts, perturb  # noqa: PLC0415

    noise = 0.0 if args.noise is None else args.noise
    env = envs.make(args.task)
    expert = experts.make(env, noise=noise)
    if args.perturb:
        env = perturb.wrap(env, args.perturb)
    extra = {"expert_noise": noise, "perturb": args.perturb or "none"}
    ds = data.collect(env, expert, args.episodes, args.seed, out=args.out, chunk_size=args.chunk_size,
                      progress=not args.no_progress, overwrite=args.overwrite, extra_meta=extra)
    print(f"{args.out}: {ds.num_episodes} episodes, {ds.obs.shape[0]} steps, "
          f"expert success {ds.meta['expert_success_rate']:.3f}")
    return 0


METAWORLD_INSTALL = ("MetaWorld is not installed here; it lives in a virtual environment of its own "
                     "(docs/metaworld.md): python -m venv .venv-metaworld && "
                     ".venv-metaworld/bin/pip install -e '.[metaworld]'")


def _collect_metaworld(args: argparse.Namespace) -> int:
    """`a3 collect --task metaworld/NAME|mt10`: successful noisy scripted-policy episodes, one dataset
    per task (mt10: `OUT/<name>/`)."""
    from a3_jax import metaworld as mw  # noqa: PLC0415

    if args.perturb:
        raise UsageError("a3 collect: --perturb is for the MJX suite's tasks, not MetaWorld's")
    names = mw.expand(args.task)
    noise = mw.DEFAULT_NOISE if args.noise is None else args.noise
    post = mw.POST_SUCCESS_STEPS if args.post_success_steps is None else args.post_success_steps
    for name in names:
        out = pathlib.Path(args.out) / name if len(names) > 1 or args.task == mw.MT10_NAME else args.out
        try:
            ds = mw.collect_demos(name, args.episodes, args.seed, out, noise=noise,
                                  post_success_steps=post, num_envs=args.envs or 8,
                                  num_workers=args.workers or 1, progress=not args.no_progress,
                                  overwrite=args.overwrite)
        except ModuleNotFoundError as error:
            if error.name != "metaworld":
                raise
            raise UsageError(METAWORLD_INSTALL) from None
        print(f"{out}: {ds.num_episodes} successful episodes, {ds.obs.shape[0]} steps, "
              f"expert success {ds.meta['expert_success_rate']:.3f}")
    return 0


def _add_commands(sub: argparse._SubParsersAction) -> None:
    """Registers every subcommand; each sets `func(args) -> int` as its handler."""
    _add_demo(sub)
    _add_collect(sub)
    _add_train(sub)
    _add_eval(sub)
    _add_plot(sub)
    _add_bench(sub)


def _benchmarks_dir():
    """`benchmarks/` of the source checkout this package runs from (an editable install)."""
    import pathlib  # noqa: PLC0415

    return pathlib.Path(__file__).resolve().parents[1] / "benchmarks"


def _docstring(path) -> str:
    """The module docstring of a Python file, from its first token: the literal alone is evaluated,
    not the whole file parsed (CPython 3.11's `ast.parse` of a long file was seen to raise "AST
    constructor recursion depth mismatch" late in a long test run)."""
    import ast  # noqa: PLC0415
    import tokenize  # noqa: PLC0415

    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.ENCODING}
    with open(path, "rb") as file:
        for token in tokenize.tokenize(file.readline):
            if token.type not in skip:
                return ast.literal_eval(token.string) if token.type == tokenize.STRING else ""
    return ""


def benchmarks() -> dict[str, str]:
    """The benchmark scripts by name, each with the first line of its docstring."""
    found = {}
    for path in sorted(_benchmarks_dir().glob("*.py")):
        doc = _docstring(path).strip()
        found[path.stem] = doc.splitlines()[0] if doc else ""
    return found


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="list the benchmarks, or run one",
                       description="Without NAME, list the scripts of benchmarks/ (each writes a "
                       "results file); with NAME, run benchmarks/NAME.py with the remaining arguments "
                       "(`a3 bench NAME --help` shows its own). Needs a source checkout.")
    p.add_argument("name", nargs="?", help="benchmark to run")
    p.add_argument("args", nargs=argparse.REMAINDER, help="its arguments")
    p.set_defaults(func=_bench)


def _bench(args: argparse.Namespace) -> int:
    import runpy  # noqa: PLC0415

    if not _benchmarks_dir().is_dir():
        raise UsageError(f"a3 bench: no benchmarks/ beside the package ({_benchmarks_dir()}); "
                         "it needs a source checkout installed with pip install -e")
    found = benchmarks()
    if args.name is None:
        width = max(map(len, found), default=0)
        for name, line in found.items():
            print(f"{name:<{width}}  {line}")
        return 0
    if args.name not in found:
        raise UsageError(f"a3 bench: unknown benchmark {args.name!r}; valid: {', '.join(found)}")
    script = _benchmarks_dir() / f"{args.name}.py"
    saved = sys.argv
    sys.argv = [str(script), *args.args]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as done:
        return done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
    finally:
        sys.argv = saved
    return 0


def _add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate commitment strategies on a task",
                       description="Evaluate strategies on a task of the suite with its bundled "
                       "policy; print the table and write a versioned JSON and CSV (one pair per "
                       "task).")
    p.add_argument("--task", required=True,
                   help="task name, or comma-separated names evaluated one after the other: "
                        f"{', '.join(TASK_NAMES)}; or MetaWorld's, in its own environment "
                        f"(docs/metaworld.md): {METAWORLD_PREFIX}NAME or {MT10_NAME}")
    p.add_argument("--strategy", default="a3,fixed-grid",
                   help="comma-separated strategy names: a3, a3-paper, a3-released, a3:FIELD=VALUE[:...] "
                        "(any A3Config option, e.g. a3:num_steps=5), fixed:L, fixed-grid, each fixed one "
                        "with :num_steps=N; ensemble[:m=M] (ACT temporal ensembling); "
                        "bid:weak=NAME[:samples=N:horizon=L:decay=R] (bidirectional decoding, NAME a "
                        "bundled policy or policy directory, or none); "
                        "autohorizon[:threshold=T:step=S:min_horizon=L:max_horizon=L:num_steps=N] "
                        "(commit up to where the action self-attention stops advancing); "
                        "moh[:ratio=R:min_horizon=L:min_voters=V] (a Mixture-of-Horizons policy's cross-horizon "
                        "agreement); adahorizon[:threshold=T:replan_threshold=R:min_horizon=L] (flow vs discrete "
                        "head disagreement); "
                        "rtc:L[:inpainting=guided|hard:max_guidance=B:overlap=exp|linear|none] (real-time chunking, for --delay); "
                        "ablation (the paper's Table 3 rows) (default: a3,fixed-grid)")
    p.add_argument("--episodes", type=_positive, default=64, help="episodes per strategy (per l for the grid)")
    p.add_argument("--perturb", default=None, help="observation perturbation, e.g. noise:0.02, mask:0.3, stale:3")
    p.add_argument("--policy", default=None, help="bundled policy name or directory (default: the task's)")
    p.add_argument("--delay", type=_count, default=0,
                   help="inference delay in control steps: each decision is computed while the previous "
                        "one executes (docs/eval.md; fixed:L, rtc:L and A³ strategies) (default 0)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--capacity", type=_positive, default=None, help="decisions per policy batch")
    p.add_argument("--out", default="a3_results", help="directory for the results files")
    p.add_argument("--no-timing", action="store_true", help="skip the per-decision latency measurement")
    p.add_argument("--distributed", action="store_true",
                   help="one process of a multi-process run, as JAX detects it from a cluster's "
                        "environment (SLURM, Open MPI, ...; docs/eval.md)")
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="one process of a multi-process run coordinated at HOST:PORT (served by "
                        "process 0); with --num-processes and --process-id")
    p.add_argument("--num-processes", type=_positive, default=None, help="processes of the run")
    p.add_argument("--process-id", type=int, default=None, help="this process's number, 0 … N-1")
    p.add_argument("--workers", type=_positive, default=None,
                   help="MetaWorld: simulator worker processes (default 1)")
    p.add_argument("--block-episodes", type=_positive, default=None,
                   help="episodes per unit of work, each kept on disk as it finishes (default: a strategy's all)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_eval, compiles=True)


def _progress_options(args: argparse.Namespace) -> dict:
    """An evaluation's progress at the terminal: a bar over episodes, with the per-strategy lines
    printed through it; with --no-progress, the lines only."""
    from tqdm.auto import tqdm

    bar = not args.no_progress
    return {"progress_bar": bar, "progress": tqdm.write if bar else print}


INTERRUPTED_STATUS = 130  # 128 + SIGINT, as shells report it


def _interrupted(kept: bool = True) -> None:
    """Ctrl-C during an evaluation: one line, then exit at once. The finished units are on disk
    already; `os._exit`, not `sys.exit`, because interpreter shutdown waits for the compiled
    rollout still in flight (seconds to minutes). `kept`: whether finished strategies were kept
    (the MJX suite's units) or only finished tasks' files (MetaWorld)."""
    sys.stdout.flush()
    note = ("the finished strategies are kept in RESULTS.partial/ beside the results file, and the same "
            "command resumes from them" if kept else "the results files of finished tasks are kept")
    # On a line of its own: a progress bar may be mid-line (its thread is stopped, not closed).
    print(f"\na3: interrupted; {note}", file=sys.stderr, flush=True)
    os._exit(INTERRUPTED_STATUS)


def _interruptible(call):
    """`call()` in a worker thread while the main thread waits on it: Python handles a signal only
    between the main thread's bytecodes, so Ctrl-C during a long XLA compile or rollout would wait
    for it to return; this way it ends the command at once (`_interrupted`). `call`'s result is
    returned and its exceptions are raised here, as if it had run in the main thread."""
    outcome = {}

    def work():
        try:
            outcome["value"] = call()
        except BaseException as error:  # noqa: BLE001 - handed to the main thread as it is
            outcome["error"] = error

    worker = threading.Thread(target=work, name="a3-work", daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(0.1)
    except KeyboardInterrupt:
        _interrupted()
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]


DELAY_NOTE = ("a3 eval: note: under --delay, A³ with its end position capped at the policy's default horizon "
              "(a3:max_horizon=L) did at least as well as uncapped A³ in every cell measured (docs/eval.md, "
              "\"Inference delay\"); a3:max_horizon=none keeps A³ uncapped without this note")


def _any_uncapped_a3(names: list[str]) -> bool:
    """Whether an A³ name among `names` (`ablation`'s rows included) leaves the end position uncapped
    without saying so (`a3:max_horizon=none` says so); names that do not parse are left to the evaluation."""
    from a3_jax.strategies import spec  # noqa: PLC0415

    def uncapped(name: str) -> bool:
        if name == "ablation":
            return any(uncapped(row) for row in spec.ABLATION)
        try:
            config = spec.a3_config(name)
        except ValueError:  # not an A³ name
            return False
        return config.max_horizon is None and "max_horizon=" not in name

    return any(uncapped(name) for name in names)


def _eval(args: argparse.Namespace) -> int:
    tasks = args.task.split(",")
    if args.delay and _any_uncapped_a3(args.strategy.split(",")):
        print(DELAY_NOTE, file=sys.stderr)
    metaworld = [t == MT10_NAME or t.startswith(METAWORLD_PREFIX) for t in tasks]
    if any(metaworld):
        if not all(metaworld):
            raise UsageError("a3 eval: MetaWorld tasks and the MJX suite's run in different environments; "
                             "evaluate them in separate commands")
        return _eval_metaworld(args, tasks)
    if args.workers is not None:
        raise UsageError("a3 eval: --workers is for MetaWorld tasks (metaworld/NAME, mt10)")
    from a3_jax.eval import processes, run

    distributed = _distributed(args)
    paths = _interruptible(lambda: run.evaluate_tasks(
        args.task.split(","), args.strategy.split(","), episodes=args.episodes, seed=args.seed,
        perturb=args.perturb, policy=args.policy, capacity=args.capacity, out_dir=args.out,
        timing=not args.no_timing, distributed=distributed, block_episodes=args.block_episodes,
        delay=args.delay, **_progress_options(args)))
    for path in paths if processes.is_writer() else ():
        print(f"wrote {path} and {path.with_suffix('.csv')}")
    return 0


def _distributed(args: argparse.Namespace) -> bool | dict:
    """`evaluate_tasks`' `distributed` from --distributed or --coordinator/--num-processes/--process-id."""
    from a3_jax.eval import processes

    explicit = (args.coordinator, args.num_processes, args.process_id)
    if all(value is None for value in explicit):
        return args.distributed
    if args.distributed:
        raise UsageError("a3 eval: give --distributed (the run as a cluster's environment describes it) "
                         "or --coordinator, --num-processes and --process-id, not both")
    missing = [flag for flag, value in zip(("--coordinator", "--num-processes", "--process-id"), explicit)
               if value is None]
    if missing:
        raise UsageError("a3 eval: a multi-process run needs --coordinator, --num-processes and "
                         f"--process-id together; missing {', '.join(missing)}")
    try:
        return processes.options(*explicit)
    except ValueError as error:
        raise UsageError(f"a3 eval: {error}") from None


def _eval_metaworld(args: argparse.Namespace, tasks: list[str]) -> int:
    """`a3 eval --task metaworld/NAME|mt10`: through the host-loop runner, one results file a task."""
    for flag, given in (("--perturb", args.perturb), ("--capacity", args.capacity),
                        ("--block-episodes", args.block_episodes), ("--distributed", args.distributed),
                        ("--coordinator", args.coordinator), ("--num-processes", args.num_processes),
                        ("--process-id", args.process_id)):
        if given is not None and given is not False:  # --process-id 0 counts as given
            raise UsageError(f"a3 eval: {flag} is for the MJX suite's tasks, not MetaWorld's")
    import importlib.util  # noqa: PLC0415

    if importlib.util.find_spec("metaworld") is None:
        raise UsageError(METAWORLD_INSTALL)
    from a3_jax.eval.metaworld import DEFAULT_POLICY, evaluate_metaworld  # noqa: PLC0415

    options = _progress_options(args)
    try:
        paths = evaluate_metaworld(tasks, args.strategy.split(","), episodes=args.episodes, seed=args.seed,
                                   policy=args.policy or DEFAULT_POLICY, num_workers=args.workers or 1,
                                   out_dir=args.out, progress=options["progress"],
                                   progress_bar=options["progress_bar"], delay=args.delay)
    except KeyboardInterrupt:
        _interrupted(kept=False)
    for path in paths:
        print(f"wrote {path} and {path.with_suffix('.csv')}")
    return 0


def _add_plot(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="draw the figures of a results file")
    p.add_argument("results", nargs="+", help="results JSON files written by a3 eval / a3 demo")
    p.add_argument("--out", default=None, help="directory for the PNGs (default: beside each file)")
    p.set_defaults(func=_plot)


def _plot(args: argparse.Namespace) -> int:
    from a3_jax.eval import plots

    for path in args.results:
        for png in plots.plot_results(path, args.out):
            print(png)
    return 0


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="A³ vs the fixed-horizon grid on a bundled task (CPU: minutes)",
                       description="Evaluate A³ and every fixed horizon on the same episodes of a "
                       "bundled MJX task with its bundled policy; print the table, save results "
                       "and plots. --gpu scales it up to 1000 episodes per strategy.")
    p.add_argument("--task", default="pick_place",
                   help="task name, or comma-separated names run one after the other (one results file "
                        f"each): {', '.join(TASK_NAMES)} (default: pick_place)")
    p.add_argument("--episodes", type=_positive, default=None, help="episodes per strategy (default 24, --gpu 1000)")
    p.add_argument("--gpu", action="store_true", help="the full-size run for a GPU")
    p.add_argument("--out", default="a3_results/demo")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--analytic", action="store_true",
                   help="instead: A³ on an analytic policy whose answer is known (no simulator)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_demo, compiles=True)


def _demo(args: argparse.Namespace) -> int:
    from a3_jax.eval import demo

    if args.analytic:
        print(demo.analytic(seed=args.seed))
        return 0
    episodes = args.episodes if args.episodes is not None else (1000 if args.gpu else 24)
    paths = _interruptible(lambda: demo.suite(args.task.split(","), episodes=episodes, out=args.out,
                                              seed=args.seed, **_progress_options(args)))
    for path in paths:
        print(f"wrote {path}")
    return 0


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the action expert by flow matching on demonstrations",
                       description="Train the reference action expert on one task or several "
                       "(multi-task) and export it to OUT/policy (load it with "
                       "a3_jax.models.load_policy). Without --data, demonstrations are collected "
                       "with the suite's scripted expert. Rerunning with the same OUT resumes.")
    p.add_argument("--task", help="task name (single-task policy)")
    p.add_argument("--tasks", help="comma-separated task names (one multi-task policy)")
    p.add_argument("--steps", type=_positive, help="optimiser steps (default: the preset's)")
    p.add_argument("--out", required=True, help="run directory (data/, checkpoints/, policy/)")
    p.add_argument("--data", nargs="+", metavar="DIR",
                   help="dataset directories, one per task, in task order")
    p.add_argument("--preset", default="small", choices=("tiny", "small", "large"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=_positive, default=200, help="episodes to collect per task")
    p.add_argument("--batch-size", type=_positive, help="training batch size (default: the preset's)")
    p.add_argument("--horizon", type=_positive, help="chunk length H (default: the preset's, 10)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (collection, training)")
    p.set_defaults(func=_train, compiles=True)


def _train(args: argparse.Namespace) -> int:
    from a3_jax.train import recipe

    if args.task and args.tasks:
        raise UsageError("a3 train: give --task or --tasks, not both")
    if args.task and "," in args.task:
        raise UsageError(f"a3 train: --task takes one task, got {args.task!r}; for one multi-task "
                         f"policy use --tasks {args.task}")
    tasks = [args.task] if args.task else [t for t in (args.tasks or "").split(",") if t]
    if not tasks and not args.data:
        raise UsageError("a3 train: name the task(s) with --task/--tasks or pass --data")
    directory, metrics = recipe.train_policy(
        tasks or None, out=args.out, steps=args.steps, data_dirs=args.data,
        model_preset=args.preset, seed=args.seed, num_episodes=args.episodes,
        batch_size=args.batch_size, horizon=args.horizon, progress=not args.no_progress)
    val = metrics["final_val_loss"]
    print(f"trained {metrics['step']} steps on {', '.join(metrics['tasks'])}: train loss "
          f"{metrics['final_train_loss']:.4f}, val loss {'-' if val is None else f'{val:.4f}'}; "
          f"policy in {directory}")
    return 0


def _collect_task(text: str) -> str:
    """argparse type of `a3 collect --task`: a suite task, `metaworld/NAME` or `mt10`."""
    if text == MT10_NAME or text.startswith(METAWORLD_PREFIX) or text in TASK_NAMES:
        return text
    raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(TASK_NAMES)}, "
                                     f"{METAWORLD_PREFIX}NAME, {MT10_NAME})")


def _add_collect(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="collect scripted-expert demonstrations into a dataset directory",
                       description="Runs a task's scripted expert batched and writes DIR/episodes.npz and "
                                   "DIR/meta.json (format: docs/data.md). Reproducible from --seed. "
                                   "MetaWorld tasks (metaworld/NAME, or mt10 for its ten into DIR/NAME/; "
                                   "docs/metaworld.md) keep only successful episodes, --episodes of them.")
    p.add_argument("--task", required=True, type=_collect_task, metavar="NAME",
                   help=f"one of: {', '.join(TASK_NAMES)}; or {METAWORLD_PREFIX}NAME (e.g. "
                        f"{METAWORLD_PREFIX}reach-v3), or {MT10_NAME}")
    p.add_argument("--episodes", type=_positive, required=True, help="number of episodes")
    p.add_argument("--out", required=True, metavar="DIR", help="dataset directory to create")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    p.add_argument("--chunk-size", type=_positive, default=256, help="episodes per compiled batch (default 256)")
    p.add_argument("--noise", type=_non_negative, default=None,
                   help="expert action noise std, action units (default 0; MetaWorld: 0.1 on the xyz deltas)")
    p.add_argument("--perturb", default="", help="observation perturbation spec, e.g. noise:0.01 (default none)")
    p.add_argument("--workers", type=_positive, default=None, help="MetaWorld: worker processes (default 1)")
    p.add_argument("--envs", type=_positive, default=None, help="MetaWorld: environments stepped together (default 8)")
    p.add_argument("--post-success-steps", type=int, default=None,
                   help="MetaWorld: steps kept after an episode's first success (default 10)")
    p.add_argument("--overwrite", action="store_true", help="replace DIR if it exists")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_collect, compiles=True)


DEBUG_HELP = "on an error, show the traceback instead of one line"
NO_CACHE_HELP = "do not keep compiled programs in the persistent compilation cache (demo, collect, train, eval)"
DETERMINISTIC_HELP = ("deterministic GPU kernels (XLA's --xla_gpu_deterministic_ops): a rerun with the same seed "
                      "gives the same episodes on a GPU too, at some speed")


def parser() -> argparse.ArgumentParser:
    """The `a3` parser: every subcommand, and `--debug`, `--no-compile-cache`, `--deterministic`
    before or after the subcommand's name."""
    main_parser = _Parser(prog="a3", description=__doc__,
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    main_parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    main_parser.add_argument("--no-compile-cache", action="store_true", help=NO_CACHE_HELP)
    main_parser.add_argument("--deterministic", action="store_true", help=DETERMINISTIC_HELP)
    main_parser.set_defaults(compiles=False)  # the commands that compile set it
    sub = main_parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_commands(sub)
    for command in sub.choices.values():  # SUPPRESS: an absent flag leaves the global one alone
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP)
        command.add_argument("--no-compile-cache", action="store_true", default=argparse.SUPPRESS,
                             help=NO_CACHE_HELP)
        command.add_argument("--deterministic", action="store_true", default=argparse.SUPPRESS,
                             help=DETERMINISTIC_HELP)
    return main_parser


def main(argv: list[str] | None = None) -> int:
    """Runs `a3 ARGV…`; returns the exit status (0, or 2 after an `a3: error:` line on stderr)."""
    set_cpu_flags()  # before any subcommand creates a JAX backend
    try:
        args = parser().parse_args(argv)
    except UsageError as error:
        print(error_line(error), file=sys.stderr)
        return USAGE_STATUS
    if args.deterministic:
        set_deterministic()  # before any subcommand creates a JAX backend
    if args.compiles and not args.no_compile_cache:
        compile_cache.enable()
    try:
        return args.func(args)
    except Exception as error:
        if args.debug or not user_error(error):
            raise
        print(error_line(error), file=sys.stderr)
        return USAGE_STATUS


if __name__ == "__main__":
    sys.exit(main())
