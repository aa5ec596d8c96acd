"""Reproduce the thesis's Figure 7.2: the five algorithms with the settings of its Table 7.1,
305,000 steps on ``BlowOut-v0``, six seeds, then their learning curves.

Runs ``python algos/<algo>.py --env-id BlowOut-v0 --seed S --total-timesteps 305000
<Table 7.1 flags> --save-model`` for every algorithm and seed, ``--jobs`` at a time, in
``--out-dir`` (runs in ``{out-dir}/runs/``, each run's output in
``{out-dir}/logs/{algo}__seed{S}.log``). A failed run does not stop the others: the
figure is drawn from the runs that finished, the failures are listed at the end, and the
exit status is 1. The figure is ``scripts/plot_learning_curves.py``'s
(``{out-dir}/learning_curves.png`` and ``.csv``): mean ± standard deviation over the
seeds, every 20th episode as in the thesis, and a dashed line at the best schedule's
return (``scripts/best_schedule.py`` with 2 switches, 97.38 on BlowOut-v0).

The Table 7.1 flags are passed explicitly (``TABLE_7_1`` below; ``--dry-run`` prints the
commands): the scripts' defaults are ours for the blow-out, and each flag's ``--help``
gives Table 7.1's value where it differs. Two of FQF's settings kept it from learning here
(learning rate 0.02, fraction learning rate 1e-8; the README says why, and the thesis's FQF
did not learn either) and its 128 fractions cost four times 32: ``--no-fqf-table-settings``
runs FQF with the script's defaults for these three instead.

``--storage URL`` puts the grid (algorithms × seeds) into an Optuna study with its grid
sampler (``sweep.py``'s storages: a journal file, or an SQLAlchemy URL such as
``postgresql://user@host/db``): the same command on any number of machines pulls the next
run that nobody has started until the grid is done, each run exactly once (``--jobs``
at a time here); each machine draws the curves of the runs it made. Two workers that draw
the same run at once leave a trial behind that did not run: it is pruned, with the user
attribute ``repeats`` (the number of the trial that made the run), and the grid's summary
counts runs, not trials. Without it, the
runs go ``--jobs`` at a time on this machine alone.

``--total-timesteps`` below 305,000 makes a quick run: the settings counted in steps
(learning starts, replay buffer size, target network interval) shrink in proportion, and
the batch size to at most the buffer, so that the run has the shape of the full one.

    python scripts/benchmarks/reproduce_thesis.py --jobs 6                      # the full 30 runs
    python scripts/benchmarks/reproduce_thesis.py --dry-run                     # print the commands
    python scripts/benchmarks/reproduce_thesis.py --seeds 1 2 --total-timesteps 20000 --jobs 2 --out-dir quick
    python scripts/benchmarks/reproduce_thesis.py --jobs 2 --storage postgresql://me@db/thesis   # on every machine
"""

from __future__ import annotations

import os
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from benchmark_common import ALGORITHMS, THESIS_TIMESTEPS, as_flags, settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, where the shared modules are
from analysis_common import ALGOS_DIR, in_parallel, pyplot, run_cli, run_logged, run_script, run_script_json
from sweep_common import open_storage, optuna_module


@dataclass
class Args:
    seeds: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    """the seeds each algorithm runs with"""
    algos: tuple[Literal["c51", "os_c51", "qrdqn", "iqn", "fqf"], ...] = ALGORITHMS
    """the algorithms to run"""
    jobs: int = 1
    """how many runs go at a time"""
    total_timesteps: int = THESIS_TIMESTEPS
    """the steps of each run (below 305000: a quick run, with the step counts of the settings scaled down)"""
    env_id: str = "BlowOut-v0"
    """the environment"""
    fqf_table_settings: bool = True
    """FQF with Table 7.1's learning rate, fraction learning rate and 128 fractions (as the thesis ran it);
    --no-fqf-table-settings: with algos/fqf.py's defaults for these three"""
    algos_dir: str = str(ALGOS_DIR)
    """the folder of the training scripts {algo}.py"""
    out_dir: str = "thesis_reproduction"
    """where the runs, their logs and the figure go"""
    reference: float | None = None
    """the dashed reference return (default on BlowOut-v0: the best schedule's, searched by scripts/best_schedule.py)"""
    every: int = 20
    """draw every this-many-th episode (the thesis: 20)"""
    moving_average: int = 1
    """smooth each run by a moving average over this many episodes first (1: none, as the thesis)"""
    dry_run: bool = False
    """only print the commands"""
    storage: str | None = None
    """an Optuna storage (journal file or SQLAlchemy URL) whose study hands the grid's runs out to every machine"""
    study: str | None = None
    """the grid's study name (default: thesis__<env-id>__<total-timesteps>)"""


@dataclass
class Job:
    algo: str
    seed: int
    command: list[str]
    log: Path


def commands(args: Args, out_dir: Path) -> list[Job]:
    jobs = []
    for algo in args.algos:
        script = Path(args.algos_dir) / f"{algo}.py"
        if not script.is_file():
            raise SystemExit(f"error: no training script {script} (set --algos-dir)")
        flags = as_flags(settings(algo, args.total_timesteps, args.fqf_table_settings))
        for seed in args.seeds:
            command = [
                sys.executable,
                str(script.resolve()),
                "--env-id",
                args.env_id,
                "--seed",
                str(seed),
                "--total-timesteps",
                str(args.total_timesteps),
                *flags,
                "--save-model",
            ]
            jobs.append(Job(algo, seed, command, out_dir / "logs" / f"{algo}__seed{seed}.log"))
    return jobs


class RunFailed(Exception):
    """A run of the grid exited with an error: its trial is marked failed, the grid goes on."""


def run_grid(args: Args, jobs: list[Job], env: dict[str, str], out_dir: Path, record) -> None:
    """The grid as an Optuna study: every worker, here and on other machines, pulls a run nobody has started;
    the runs that failed or were interrupted before are run again."""
    optuna = optuna_module()
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.ERROR)  # not the grid sampler's warning when it hands a run out again
    by_key = {(job.algo, job.seed): job for job in jobs}
    grid = {"algo": list(args.algos), "seed": list(args.seeds)}

    class Grid(optuna.samplers.GridSampler):
        def after_trial(self, study, trial, state, values) -> None:
            """The grid sampler stops the study once every point is finished, failed ones included; the
            objective below stops it instead, so that the failed runs queued again are run too."""

    study = optuna.create_study(
        study_name=args.study or f"thesis__{args.env_id}__{args.total_timesteps}",
        storage=open_storage(args.storage),
        sampler=Grid(grid),
        load_if_exists=True,
    )

    def states_of_runs() -> dict[tuple, set]:
        """For every run of the grid, the states of its trials so far."""
        states = {key: set() for key in by_key}
        for t in study.get_trials(deepcopy=False):
            params = t.params or t.system_attrs.get("fixed_params", {})  # a queued trial has only these
            key = (params.get("algo"), params.get("seed"))
            if key in states:
                states[key].add(t.state)
        return states

    for key, states in states_of_runs().items():  # again: the runs that failed or were interrupted, unless queued or going
        if TrialState.FAIL in states and not states & {TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING}:
            study.enqueue_trial({"algo": key[0], "seed": key[1]})

    def summary() -> str:
        """The grid's runs, and the trials that repeated one of them without running it."""
        done = sum(TrialState.COMPLETE in states for states in states_of_runs().values())
        repeats = sum("repeats" in t.user_attrs for t in study.get_trials(deepcopy=False))
        return f"{done} of {len(by_key)} runs done, each by one trial" + (
            f"; {repeats} more trials drew a run already taken and were pruned without running" if repeats else ""
        )

    if all(TrialState.COMPLETE in states for states in states_of_runs().values()):
        print(f"the grid of study {study.study_name} is done: every run has finished ({summary()})")
        return

    def objective(trial) -> float:
        key = (trial.suggest_categorical("algo", grid["algo"]), trial.suggest_categorical("seed", grid["seed"]))
        # when every run has been handed out, the grid sampler hands out one again, and two workers may draw the
        # same one at once: a run belongs to its earliest trial, and a later one leaves it
        for other in trial.study.get_trials(deepcopy=False, states=(TrialState.RUNNING, TrialState.COMPLETE)):
            if other.params == trial.params and (other.state == TrialState.COMPLETE or other.number < trial.number):
                started = {TrialState.RUNNING, TrialState.COMPLETE, TrialState.FAIL}
                if all(states & started for states in states_of_runs().values()):
                    trial.study.stop()  # nothing left to start: this worker is done
                trial.set_user_attr("repeats", other.number)
                raise optuna.TrialPruned(f"{key} is trial {other.number}'s")
        job = by_key[key]
        code, seconds = run_logged(job.command, out_dir, job.log, env)
        record(job, code, seconds)
        if code != 0:
            raise RunFailed(f"{job.algo} seed {job.seed}: exit {code}, see {job.log}")
        return seconds  # a grid optimises nothing: the value is the run's wall time

    study.optimize(objective, n_jobs=args.jobs, catch=(RunFailed,))
    print(f"the grid of study {study.study_name}: {summary()}")


def best_schedule_return(env_id: str) -> float:
    """The best return of a valve schedule with at most 2 switches on `env_id` (``scripts/best_schedule.py``)."""
    printed, result = run_script_json("best_schedule.py", "--json-out", "--env-id", env_id, "--max-switches", "2")
    print(printed, end="")
    return result["plants"][0]["best_return"]


def main(args: Args) -> Path:
    if args.jobs < 1 or args.total_timesteps < 1 or not args.seeds or not args.algos:
        raise SystemExit("error: --jobs and --total-timesteps must be positive, and --seeds and --algos not empty")
    out_dir = Path(args.out_dir).resolve()
    jobs = commands(args, out_dir)
    if args.dry_run:
        print(f"# in {out_dir}, {args.jobs} at a time:")
        for job in jobs:
            print(shlex.join(job.command) + f" > {job.log} 2>&1")
        return out_dir
    pyplot()  # before hours of training, not after: says what to install if matplotlib is missing

    (out_dir / "logs").mkdir(parents=True, exist_ok=True)
    runs_dir = out_dir / "runs"
    before = set(runs_dir.glob("*")) if runs_dir.exists() else set()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # runs side by side share the cores: the scripts train on one torch thread, and this caps the other OpenMP
    # pools under them (BLAS) to each run's share
    env.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // args.jobs)))
    print(f"{len(jobs)} runs of {args.total_timesteps} steps on {args.env_id}, {args.jobs} at a time, in {out_dir}")
    finished, failed = [], []

    def record(job: Job, code: int, seconds: float) -> None:
        if code == 0:
            finished.append(job)
            outcome = f"done in {seconds:.0f} s"
        else:
            failed.append((job, code))
            outcome = f"FAILED (exit {code}) after {seconds:.0f} s, see {job.log}"
        print(f"[{len(finished) + len(failed)}/{len(jobs)}] {job.algo} seed {job.seed}: {outcome}", flush=True)

    if args.storage:
        run_grid(args, jobs, env, out_dir, record)
    else:
        results = in_parallel(lambda job: run_logged(job.command, out_dir, job.log, env), jobs, args.jobs)
        for job, (code, seconds) in zip(jobs, results):
            record(job, code, seconds)

    new_runs = sorted(set(runs_dir.glob(f"{args.env_id}__*")) - before) if runs_dir.exists() else []
    done = {(job.algo, str(job.seed)) for job in finished}
    runs = [r for r in new_runs if tuple(r.name.split("__")[1:3]) in done]
    if runs:
        reference = args.reference
        if reference is None and args.env_id == "BlowOut-v0":
            reference = best_schedule_return(args.env_id)
        curves = ["--runs", *(str(r) for r in runs), "--every", str(args.every), "--moving-average", str(args.moving_average)]
        curves += ["--reference", str(reference)] if reference is not None else []
        curves += ["--reference-label", "best schedule", "--out", str(out_dir / "learning_curves")]
        title = f"{args.env_id}, {args.total_timesteps} steps, Table 7.1 settings"
        print(run_script("plot_learning_curves.py", *curves, "--title", title), end="")
    if failed:
        listing = "\n".join(f"  {job.algo} seed {job.seed}: exit {code}, log {job.log}" for job, code in failed)
        raise SystemExit(
            f"error: {len(failed)} of {len(jobs)} runs failed"
            + (" (the figure shows the others)" if runs else "")
            + f":\n{listing}"
        )
    return out_dir


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
