"""Hyperparameter sweeps of the five algos/ scripts on Optuna, from one machine to many.

Each trial runs a script as it is, ``python algos/<algo>.py --env-id ... <--fixed-flags>
<sampled flags>``: a trial is exactly a run you could repeat from its command line, which
is printed when it starts and stored with the trial (``command``). The sampled flags come
from a built-in space per algorithm (``SPACES``) or from a TOML file of yours
(``--space``): one table per flag, with ``low``/``high`` (``log = true`` for a log scale,
``step`` for integers) or ``choices``::

    [learning-rate]
    low = 1e-4
    high = 3e-3
    log = true

    [gamma]
    choices = [0.98, 0.99, 0.995]

The objective is the greedy return the script prints at every ``--eval-interval``
(``eval/greedy_return``): each evaluation is reported to Optuna as it happens, so that the
pruner (median by default) stops a bad trial early, and the trial's value is the mean of
its last ``--last-evaluations`` evaluations, not one lucky one. ``--sampler`` proposes the
flags: TPE (Optuna's default), multivariate TPE, or at random. A trial whose run fails (bad
flags, an FMU failure that kills the process) is marked failed with its last output lines
and the sweep goes on, with the run's error line printed. Ctrl-C (to the sweep alone or to
its whole process group) reaches each running trial's run exactly once, which then saves its
model and checkpoint: the trial is marked failed, with the user attributes ``interrupted`` and
``checkpoint`` (the file to ``--resume`` the run from), both in ``trials.csv``; a run that
finishes anyway keeps its result. As in RL Zoo, only complete, pruned and running trials count
toward ``--trials``: failed and interrupted ones are replaced, so the same command after a
Ctrl-C runs the trials still missing. A proposal whose flags a complete, pruned or running
trial already has is not run again (the trial fails with the user attribute ``repeats``, the
number of that trial). A worker stops after 3 failed trials in a row, which bad flags would
otherwise repeat forever, or after 10 repeated proposals in a row, when the space has (nearly)
no flags left to try; a sweep that ends with fewer than ``--trials`` trials exits with status 1
and one line that says how many are missing and why.

The study lives in ``--storage``: by default a journal file (``<out-dir>/<study>/journal.log``)
that any number of processes on this machine share safely; any SQLAlchemy URL, e.g.
``postgresql://user@host/db``, for many machines: the same command on each joins one study
(``--study``, loaded if it exists; on a fresh PostgreSQL database one process at a time
creates Optuna's tables), until the study holds ``--trials`` trials (workers that finish at
the same moment may each start one more). With ``--seed``, trial n's flags are drawn from the
seed and n: a resumed or joined study goes on with new proposals, and the same commands on a
fresh study propose the same flags trial by trial (TPE's, given the same results). ``--workers K`` runs K worker processes here. At
the end, or with ``--report`` on an existing study: the best trial's command, every trial
in ``trials.csv``, and the figures ``optimization_history.png`` and
``param_importances.png``, in ``<out-dir>/<study>/``.

    python scripts/sweep.py --algo qrdqn --env-id BlowOut-v0 --trials 40 --workers 2
    python scripts/sweep.py --algo c51 --env-id CartPole-v1 --space my_space.toml --storage postgresql://me@db/sweeps \
        --fixed-flags="--total-timesteps 50000 --eval-interval 5000"
    python scripts/sweep.py --algo qrdqn --env-id BlowOut-v0 --report

Needs the ``sweep`` extra: ``pip install -e ".[sweep]"`` (Optuna, and psycopg for PostgreSQL).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import multiprocessing
import os
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from analysis_common import ALGOS_DIR, import_script, pyplot, run_cli
from envs.specs import closest_matches
from sweep_common import open_storage, optuna_module, shown, why_not_written

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib


#: what every script has, around the defaults that learn the blow-out (BENCHMARKS.md §4)
COMMON_SPACE = {
    "learning-rate": {"low": 1e-4, "high": 3e-3, "log": True},
    "gamma": {"choices": [0.95, 0.98, 0.99, 0.995]},
    "batch-size": {"choices": [32, 64, 128, 256]},
    "train-frequency": {"choices": [1, 2, 4, 8]},
    "target-network-frequency": {"choices": [250, 500, 1000, 2000, 5000]},
    "n-step": {"choices": [1, 3, 5]},
    "exploration-fraction": {"low": 0.05, "high": 0.5},
}
#: each script's own size of the return distribution
SPACES = {
    "c51": {**COMMON_SPACE, "n-atoms": {"choices": [51, 101, 201]}},
    "os_c51": {**COMMON_SPACE, "n-atoms": {"choices": [51, 101, 201]}},
    "qrdqn": {**COMMON_SPACE, "n-quantiles": {"choices": [25, 50, 100]}},
    "iqn": {**COMMON_SPACE, "num-tau-samples": {"choices": [8, 16, 32, 64]}},  # N' = N: the target's samples too
    "fqf": {**COMMON_SPACE, "num-fractions": {"choices": [8, 16, 32, 64]}},
}
#: the line each script prints after a greedy evaluation
GREEDY_LINE = re.compile(r"global_step=(\d+), greedy_return=(\S+)")
#: a worker that fails this many trials in a row stops: its runs fail for a reason no sampled flag changes
MAX_FAILURES_IN_A_ROW = 3
#: a worker whose sampler proposes this many flag sets in a row that the study has run stops: the space is (nearly)
#: exhausted. Cheap, as a repeat runs nothing: more than the failures, not to stop on a run of bad luck
MAX_REPEATS_IN_A_ROW = 10


@dataclass
class Args:
    algo: Literal["c51", "os_c51", "qrdqn", "iqn", "fqf"] = "qrdqn"
    """the script to tune, algos/<algo>.py"""
    env_id: str = "BlowOut-v0"
    """the environment of every trial (FMU-v0 too: give its description in --fixed-flags)"""
    trials: int = 40
    """the study's size: workers here and on other machines start trials until it holds this many complete, pruned
    or running ones (failed and interrupted ones are replaced)"""
    fixed_flags: str = "--total-timesteps 20000 --eval-interval 2000 --eval-episodes 1"
    """flags every trial gets, before the sampled ones: one shell-quoted string, given as --fixed-flags="..." """
    space: str | None = None
    """a TOML file of the flags to sample (default: the built-in space of --algo, SPACES)"""
    last_evaluations: int = 3
    """a trial's value: the mean greedy return of its last this-many evaluations"""
    pruner: Literal["median", "none"] = "median"
    """stop trials whose greedy return is below the median of the finished trials' at the same step"""
    pruner_startup_trials: int = 5
    """the median pruner prunes nothing before this many trials have finished"""
    pruner_warmup_fraction: float = 1 / 3
    """nor before a trial has run this fraction of its --total-timesteps (RL Zoo: a third of its evaluations),
    since an untrained network's greedy return says nothing"""
    sampler: Literal["tpe", "multivariate-tpe", "random"] = "tpe"
    """how the flags are proposed: TPE, each flag on its own (Optuna's default); TPE of the flags jointly, which
    learns how they go together (learning rate and batch size, say); or at random"""
    sampler_startup_trials: int = 10
    """TPE proposes at random until the study holds this many finished trials (Optuna's n_startup_trials)"""
    storage: str | None = None
    """a journal file, or an SQLAlchemy URL such as postgresql://user@host/db (default: <out-dir>/<study>/journal.log)"""
    study: str | None = None
    """the study's name (default: <algo>__<env-id>); an existing study of that name is continued"""
    workers: int = 1
    """worker processes on this machine, each running one trial at a time"""
    seed: int | None = None
    """seed of the sampler: trial n's flags are drawn from the seed and n, so that a resumed study goes on with new
    proposals and the same commands propose the same flags again"""
    out_dir: str = "sweeps"
    """where each trial's run directory and log, the CSV and the figures go (<out-dir>/<study>/)"""
    report: bool = False
    """only report on the existing study: best command, CSV, figures"""


class TrialFailed(Exception):
    """The trial's run ended with an error: the trial is marked failed and the sweep goes on."""


class TrialRepeated(Exception):
    """The trial's flags are those of a trial that has run or is running: the trial is marked failed, unrun."""


class TrialInterrupted(Exception):
    """The sweep was stopped while the trial ran: the trial is marked failed and interrupted, and the worker stops."""


class StopSignal:
    """SIGINT or SIGTERM to a worker, passed on once to the run of its trial. The run lies in a process group of its
    own, so that this is the only signal it gets: Ctrl-C reaches the sweep, its workers or both, and a second signal
    would stop the run before it saves its model and checkpoint."""

    def __init__(self):
        self.signum = None
        self.run: subprocess.Popen | None = None
        self.passed_on = False
        for signum in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(signum) is not signal.SIG_IGN:  # not where a background shell left it ignored
                signal.signal(signum, self.handle)

    def handle(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
        self.pass_on()

    def pass_on(self) -> None:
        """The signal to the run, once, if both have come."""
        if self.signum is not None and self.run is not None and not self.passed_on:
            self.passed_on = True
            self.run.send_signal(self.signum)


def load_space(args: Args, flag_names: set[str]) -> dict[str, dict]:
    """The flags to sample, each checked against the script's flags and the format above."""
    if args.space is None:
        stale = sorted(set(SPACES[args.algo]) - flag_names)
        if stale:  # a flag the script no longer has would fail every trial
            raise SystemExit(f"error: the built-in space of {args.algo} (SPACES) names {', '.join('--' + f for f in stale)}, which {args.algo}.py has no more")  # fmt: skip
        return SPACES[args.algo]
    path = Path(args.space)
    if not path.is_file():
        raise SystemExit(f"error: --space {path}: no such file")
    try:
        space = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise SystemExit(f"error: --space {path} is not valid TOML: {error}") from None
    if not space:
        raise SystemExit(f"error: --space {path} names no flag to sample")
    for flag, spec in space.items():
        if flag not in flag_names:
            hint = closest_matches(flag, sorted(flag_names))
            raise SystemExit(f"error: --space {path}: {args.algo}.py has no flag --{flag}{hint}")
        if not isinstance(spec, dict) or set(spec) - {"low", "high", "log", "step", "choices"}:
            raise SystemExit(f"error: --space {path}, [{flag}]: give low and high (with log or step), or choices")
        if "choices" in spec:
            if not isinstance(spec["choices"], list) or not spec["choices"]:
                raise SystemExit(f"error: --space {path}, [{flag}]: choices must be a non-empty list")
        elif not ("low" in spec and "high" in spec and spec["low"] < spec["high"]):
            raise SystemExit(f"error: --space {path}, [{flag}]: needs low < high, or choices")
    return space


def suggest(trial, space: dict[str, dict]) -> list[str]:
    """The trial's sampled flags, as command-line words."""
    words = []
    for flag, spec in space.items():
        if "choices" in spec:
            value = trial.suggest_categorical(flag, spec["choices"])
        elif isinstance(spec["low"], int) and isinstance(spec["high"], int):
            value = trial.suggest_int(flag, spec["low"], spec["high"], step=spec.get("step", 1), log=spec.get("log", False))
        else:
            value = trial.suggest_float(flag, spec["low"], spec["high"], log=spec.get("log", False))
        words += [f"--{flag}", str(value)]
    return words


def study_paths(args: Args) -> tuple[str, Path, str]:
    """The study's name, its folder and its storage."""
    name = args.study or f"{args.algo}__{args.env_id}"
    folder = Path(args.out_dir) / name
    return name, folder, args.storage or str(folder / "journal.log")


def make_objective(args: Args, space: dict, folder: Path, fixed: list[str], stop: StopSignal):
    optuna = optuna_module()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // args.workers)))

    def objective(trial) -> float:
        command = ["python", f"algos/{args.algo}.py", "--env-id", args.env_id, *fixed, *suggest(trial, space)]
        trial.set_user_attr("command", shlex.join(command))
        repeated = repeated_trial(trial)
        if repeated is not None:
            trial.set_user_attr("repeats", repeated.number)
            print(f"trial {trial.number}: the flags of trial {repeated.number}, not run again", flush=True)
            raise TrialRepeated
        print(f"trial {trial.number}: {shlex.join(command)}", flush=True)
        trial_dir = folder / f"trial_{trial.number:04d}"
        trial_dir.mkdir(parents=True, exist_ok=True)
        returns, last_lines = [], deque(maxlen=20)
        with (
            open(trial_dir / "log.txt", "w", buffering=1) as log,
            subprocess.Popen(
                [sys.executable, str(ALGOS_DIR / f"{args.algo}.py"), *command[2:]],
                cwd=trial_dir,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,  # no Ctrl-C of the terminal's: StopSignal passes one on
            ) as process,
        ):
            stop.run, stop.passed_on = process, False
            stop.pass_on()  # a signal that came before the run did
            # to its end, stopped or not: the lines after a stop say where the model and checkpoint went
            for line in process.stdout:
                log.write(line)
                last_lines.append(line)
                evaluation = GREEDY_LINE.match(line)
                if evaluation:
                    step, value = int(evaluation.group(1)), float(evaluation.group(2))
                    returns.append(value)
                    trial.report(value, step)
                    if trial.should_prune() and not stop.passed_on:  # a second signal would cut the run's save short
                        process.terminate()
                        process.wait()
                        print(f"trial {trial.number}: pruned at step {step} (greedy return {value:.2f})", flush=True)
                        raise optuna.TrialPruned(f"greedy return {value} at step {step}")
            code = process.wait()
            stop.run = None
        if stop.passed_on and code != 0:  # a run that finished before the signal keeps its result
            mark_interrupted(trial, trial_dir)
            raise TrialInterrupted
        if code != 0:
            trial.set_user_attr("last_output", "".join(last_lines))
            error_line = next((line.strip() for line in reversed(last_lines) if line.strip()), "no output")
            raise TrialFailed(f"exit status {code}: {error_line}")
        if not returns:
            raise TrialFailed("the run printed no greedy evaluation: give --eval-interval in --fixed-flags")
        value = sum(returns[-args.last_evaluations :]) / len(returns[-args.last_evaluations :])
        print(f"trial {trial.number}: {value:.2f}", flush=True)
        return value

    return objective


def repeated_trial(trial):
    """The trial that has run, or is running, with this trial's flags, if any. Each trial writes its flags before it
    looks, so of two running with the same flags the later sees the earlier, and it is the later that yields."""
    from optuna.trial import TrialState

    for other in trial.study.get_trials(deepcopy=False, states=counted_states()):
        if other.number != trial.number and other.params == trial.params:
            if other.state != TrialState.RUNNING or other.number < trial.number:
                return other
    return None


def mark_interrupted(trial, trial_dir: Path) -> None:
    """Optuna has no interrupted state: the trial fails, and these user attributes tell it from a run that failed
    and say where its run can be resumed from (python algos/<algo>.py --resume <checkpoint>)."""
    trial.set_user_attr("interrupted", True)
    checkpoint = next(trial_dir.glob("runs/*/checkpoint.pt"), None)  # what the run saved on SIGINT
    if checkpoint is not None:
        trial.set_user_attr("checkpoint", str(checkpoint.resolve()))


def counted_states() -> tuple:
    """The trials that count toward --trials, as in RL Zoo: the running ones too, else every worker would start one
    more when the study is nearly full; not the failed or interrupted ones, which are replaced."""
    from optuna.trial import TrialState

    return TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING


def counted_trials(study) -> int:
    return len(study.get_trials(deepcopy=False, states=counted_states()))


def make_sampler(args: Args):
    """The sampler of --sampler; with --seed, one whose random numbers for trial n come from the seed and n alone. A
    sampler seeded once per process would start its sequence again in each: a resumed study, or a worker beside
    another, would propose the flags of its first trials again."""
    optuna = optuna_module()

    def build(seed: int | None):
        if args.sampler == "random":
            return optuna.samplers.RandomSampler(seed=seed)
        return optuna.samplers.TPESampler(
            n_startup_trials=args.sampler_startup_trials, multivariate=args.sampler == "multivariate-tpe", seed=seed
        )

    if args.seed is None:
        return build(None)

    class SeededPerTrial(optuna.samplers.BaseSampler):
        def __init__(self):
            self.sampler = build(args.seed)

        def before_trial(self, study, trial) -> None:
            import numpy

            self.sampler = build(int(numpy.random.SeedSequence([args.seed, trial.number]).generate_state(1)[0]))
            self.sampler.before_trial(study, trial)

        def infer_relative_search_space(self, study, trial):
            return self.sampler.infer_relative_search_space(study, trial)

        def sample_relative(self, study, trial, search_space):
            return self.sampler.sample_relative(study, trial, search_space)

        def sample_independent(self, study, trial, param_name, param_distribution):
            return self.sampler.sample_independent(study, trial, param_name, param_distribution)

        def after_trial(self, study, trial, state, values) -> None:
            self.sampler.after_trial(study, trial, state, values)

    return SeededPerTrial()


def work(args: Args, index: int, stop_reasons) -> None:
    """One worker: trials of the study, one at a time, until the study is full or a stop signal comes (exit status
    130). Where it stops before, it puts the reason on ``stop_reasons``."""
    stop = StopSignal()
    optuna = optuna_module()
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    name, folder, storage = study_paths(args)
    fixed = fixed_flags(args)
    space = load_space(args, flag_names(args.algo))
    warmup_steps = int(args.pruner_warmup_fraction * total_timesteps(args, fixed))
    pruner = (
        optuna.pruners.MedianPruner(n_startup_trials=args.pruner_startup_trials, n_warmup_steps=warmup_steps)
        if args.pruner == "median"
        else optuna.pruners.NopPruner()
    )
    study = optuna.create_study(
        study_name=name,
        storage=open_storage(storage),
        sampler=make_sampler(args),
        pruner=pruner,
        direction="maximize",
        load_if_exists=True,
    )
    objective = make_objective(args, space, folder, fixed, stop)
    # ask and tell rather than study.optimize: a failed trial is one line of ours, not Optuna's traceback
    failures_in_a_row = repeats_in_a_row = 0
    while stop.signum is None and counted_trials(study) < args.trials:
        trial = study.ask()
        try:
            value = objective(trial)
        except optuna.TrialPruned:
            study.tell(trial, state=TrialState.PRUNED)
            failures_in_a_row = repeats_in_a_row = 0
        except TrialRepeated:
            study.tell(trial, state=TrialState.FAIL)
            repeats_in_a_row += 1
            if repeats_in_a_row >= MAX_REPEATS_IN_A_ROW:
                stop_reasons.put(
                    f"worker {index} stopped after {repeats_in_a_row} proposals in a row of flags the study has run "
                    "(its space has few or none left)"
                )
                break
        except TrialFailed as error:
            study.tell(trial, state=TrialState.FAIL)
            print(f"trial {trial.number} failed: {error}", flush=True)
            failures_in_a_row, repeats_in_a_row = failures_in_a_row + 1, 0
            if failures_in_a_row >= MAX_FAILURES_IN_A_ROW:
                stop_reasons.put(
                    f"worker {index} stopped after {failures_in_a_row} failed trials in a row (the last: trial "
                    f"{trial.number}, its output in its log.txt)"
                )
                break
        except TrialInterrupted:
            study.tell(trial, state=TrialState.FAIL)
        except BaseException:  # a fault of the sweep's own: the trial is not left running forever
            study.tell(trial, state=TrialState.FAIL)
            raise
        else:
            study.tell(trial, value)
            failures_in_a_row = repeats_in_a_row = 0
    if stop.signum is not None:
        sys.exit(130)


def fixed_flags(args: Args) -> list[str]:
    """--fixed-flags as words; those that name a file here (an FMU-v0 description, say) made absolute, since
    each trial runs in its own folder."""
    return [str(Path(word).resolve()) if Path(word).is_file() else word for word in shlex.split(args.fixed_flags)]


@functools.cache
def script_args(algo: str) -> type:
    """The ``Args`` of algos/<algo>.py, its flags and their defaults."""
    return import_script(str(ALGOS_DIR / f"{algo}.py")).Args


def total_timesteps(args: Args, fixed: list[str]) -> int:
    """A trial's --total-timesteps: the fixed flags', else the script's default."""
    if "--total-timesteps" in fixed:
        return int(fixed[fixed.index("--total-timesteps") + 1])
    return script_args(args.algo)().total_timesteps


def flag_names(algo: str) -> set[str]:
    return {field.name.replace("_", "-") for field in dataclasses.fields(script_args(algo))}


def check_fixed_flags(args: Args) -> None:
    """Bad --fixed-flags would fail every trial: say so before the first."""
    import tyro

    try:
        tyro.cli(script_args(args.algo), args=["--env-id", args.env_id, *fixed_flags(args)])
    except SystemExit:
        raise SystemExit(f"error: --fixed-flags {args.fixed_flags!r} are not flags of {args.algo}.py (its message is above)")


def report(args: Args) -> None:
    """The best trial's command, every trial in trials.csv, and the figures."""
    optuna = optuna_module()
    name, folder, storage = study_paths(args)
    if "://" not in storage and not Path(storage).is_file():  # opening a journal would leave an empty one behind
        raise SystemExit(f"error: no study {name}: the journal file {storage} does not exist")
    try:
        study = optuna.load_study(study_name=name, storage=open_storage(storage))
    except KeyError:
        raise SystemExit(f"error: no study {name} in {shown(storage)}") from None
    trials = study.get_trials(deepcopy=False)
    states = {state: sum(t.state == state for t in trials) for state in optuna.trial.TrialState}
    interrupted = sum(bool(t.user_attrs.get("interrupted")) for t in trials)
    repeats = sum("repeats" in t.user_attrs for t in trials)
    writable_folder(folder)
    params = sorted({param for t in trials for param in t.params})
    with open(folder / "trials.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(
            ["number", "state", "interrupted", "repeats", "value", "seconds", "last_step", *params, "command", "checkpoint"]
        )
        for t in trials:
            seconds = (t.datetime_complete - t.datetime_start).total_seconds() if t.datetime_complete else ""
            last_step = max(t.intermediate_values, default="")
            writer.writerow(
                [
                    t.number,
                    t.state.name,
                    "yes" if t.user_attrs.get("interrupted") else "",
                    t.user_attrs.get("repeats", ""),
                    "" if t.value is None else t.value,
                    seconds,
                    last_step,
                    *(t.params.get(p, "") for p in params),
                    t.user_attrs.get("command", ""),
                    t.user_attrs.get("checkpoint", ""),
                ]
            )
    print(
        f"study {name} ({shown(storage)}): {len(trials)} trials, {states[optuna.trial.TrialState.COMPLETE]} complete, "
        f"{states[optuna.trial.TrialState.PRUNED]} pruned, {states[optuna.trial.TrialState.FAIL]} failed "
        f"({interrupted} interrupted), {states[optuna.trial.TrialState.RUNNING]} running"
        + (f"; {repeats} repeated the flags of another and did not run" if repeats else "")
    )
    print(f"wrote {folder / 'trials.csv'}")
    if not states[optuna.trial.TrialState.COMPLETE]:
        print("no trial has completed yet: no best trial")
        return
    best = study.best_trial
    print(
        f"best: trial {best.number}, value {best.value:.2f}; rerun it from the repository root:\n{best.user_attrs['command']}"
    )
    plt = pyplot()
    from optuna.visualization import matplotlib as optuna_plots

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)

    figures = {"optimization_history": lambda: optuna_plots.plot_optimization_history(study)}
    if states[optuna.trial.TrialState.COMPLETE] >= 2 and params:
        evaluator = optuna.importance.PedAnovaImportanceEvaluator()
        figures["param_importances"] = lambda: optuna_plots.plot_param_importances(study, evaluator=evaluator)
    for figure, plot in figures.items():
        try:
            axes = plot()
        except (ValueError, RuntimeError) as error:  # e.g. parameters that never varied
            print(f"no {figure}.png: {error}")
            continue
        axes.figure.savefig(folder / f"{figure}.png", dpi=120, bbox_inches="tight")
        plt.close(axes.figure)
        print(f"wrote {folder / f'{figure}.png'}")


def writable_folder(folder: Path) -> None:
    """Stop with one line where the study's folder (of --out-dir) cannot be made or written."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as error:
        raise SystemExit(f"error: cannot write in {folder} (of --out-dir): {why_not_written(error)}") from None


def main(args: Args) -> None:
    if args.trials < 1 or args.workers < 1 or args.last_evaluations < 1:
        raise SystemExit("error: --trials, --workers and --last-evaluations must be >= 1")
    if args.sampler_startup_trials < 0:
        raise SystemExit(f"error: --sampler-startup-trials ({args.sampler_startup_trials}) must be >= 0")
    if not 0 <= args.pruner_warmup_fraction < 1:
        raise SystemExit(f"error: --pruner-warmup-fraction ({args.pruner_warmup_fraction}) must lie in [0, 1)")
    optuna = optuna_module()
    if args.report:
        report(args)
        return
    load_space(args, flag_names(args.algo))
    check_fixed_flags(args)
    name, folder, storage = study_paths(args)
    writable_folder(folder)
    study = optuna.create_study(study_name=name, storage=open_storage(storage), direction="maximize", load_if_exists=True)
    for key, value in (("algo", args.algo), ("env_id", args.env_id), ("fixed_flags", args.fixed_flags)):
        started_with = study.user_attrs.get(key)
        if started_with is None:
            study.set_user_attr(key, value)
        elif started_with != value:
            raise SystemExit(
                f"error: study {name} in {shown(storage)} was started with --{key.replace('_', '-')} "
                f"{started_with!r}, not {value!r}: give another --study"
            )
    so_far = counted_trials(study)
    remaining = max(args.trials - so_far, 0)
    print(
        f"study {name} in {shown(storage)}: {so_far} trials so far (complete, pruned or running; failed "
        f"and interrupted ones are replaced), {remaining} to go on {min(args.workers, remaining)} worker(s) here",
        flush=True,
    )
    start = time.time()
    context = multiprocessing.get_context("spawn")
    stop_reasons = context.SimpleQueue()
    workers = [context.Process(target=work, args=(args, i, stop_reasons)) for i in range(min(args.workers, remaining))]
    for worker in workers:
        worker.start()
    try:
        for worker in workers:
            worker.join()
    except KeyboardInterrupt:  # the workers stop their trials cleanly and mark them failed
        for worker in workers:
            if worker.is_alive():
                os.kill(worker.pid, signal.SIGINT)
        for worker in workers:
            worker.join()
        print(f"stopped after {time.time() - start:.0f} s; the same command continues the study {name} in {shown(storage)}")
        sys.exit(130)
    print(f"sweep done in {time.time() - start:.0f} s")
    report(args)
    held = counted_trials(study)
    if held < args.trials:
        reasons = [stop_reasons.get() for _ in workers if not stop_reasons.empty()]
        reasons += [f"worker {i} exited with status {w.exitcode}" for i, w in enumerate(workers) if w.exitcode]
        why = "; ".join(reasons) or "trials that ran elsewhere when the workers here stopped have failed since"
        raise SystemExit(
            f"error: the study {name} holds {held} of the {args.trials} trials asked for (complete, pruned or running): "
            f"{args.trials - held} missing, as {why}"
        )


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
