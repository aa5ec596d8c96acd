"""Tests of scripts/sweep.py and reproduce_thesis.py --storage, with the real engines: Optuna's journal file,
a throwaway PostgreSQL server, and real training runs of the scripts."""

import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState

from conftest import load_script

REPO = Path(__file__).resolve().parents[1]
SWEEP = REPO / "scripts" / "sweep.py"
REPRODUCE = REPO / "scripts" / "benchmarks" / "reproduce_thesis.py"
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
#: a run on CartPole-v1 for 4,000 steps with a greedy evaluation every 500: a trial of a few seconds
CARTPOLE_RUN = (
    "--total-timesteps 4000 --learning-starts 1000 --eval-interval 500 --eval-episodes 2 "
    "--batch-size 64 --train-frequency 2 --target-network-frequency 250 --exploration-fraction 0.16 --end-e 0.04"
)
#: the same run of c51.py
CARTPOLE_FLAGS = f"--fixed-flags={CARTPOLE_RUN} --n-atoms 51"
#: half the trials cannot learn (a learning rate of 1e-9 moves no weight in these few steps): the pruner has
#: something to cut
LEARNING_RATE_SPACE = "[learning-rate]\nchoices = [0.0023, 1e-9]\n"


def sweep(cwd: Path, *flags: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SWEEP), *flags], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout
    )


def journal_study(path: Path, name: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=JournalStorage(JournalFileBackend(str(path))))


def check_sweep_of_six_trials(tmp_path: Path, *storage_flags: str) -> optuna.Study:
    """Two worker processes complete a 6-trial sweep of c51.py on CartPole-v1, prune a trial, and print a best
    command that reruns; returns the study."""
    (tmp_path / "space.toml").write_text(LEARNING_RATE_SPACE)
    result = sweep(
        tmp_path,
        "--algo",
        "c51",
        "--env-id",
        "CartPole-v1",
        "--trials",
        "6",
        "--workers",
        "2",
        "--space",
        "space.toml",
        "--seed",
        "3",
        "--pruner-startup-trials",
        "1",
        CARTPOLE_FLAGS,
        *storage_flags,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    folder = tmp_path / "sweeps" / "c51__CartPole-v1"
    storage = (
        storage_flags[1].replace("postgresql://", "postgresql+psycopg://")
        if storage_flags
        else JournalStorage(JournalFileBackend(str(folder / "journal.log")))
    )
    study = optuna.load_study(study_name="c51__CartPole-v1", storage=storage)
    trials = study.get_trials()
    assert sorted(t.number for t in trials) == list(range(6))
    assert all(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials)
    pruned = [t for t in trials if t.state == TrialState.PRUNED]
    assert pruned and all(t.params["learning-rate"] == 1e-9 for t in pruned)
    assert all(len(t.intermediate_values) >= 1 for t in trials)  # every evaluation was reported as it came
    # the value is the mean of the last 3 evaluations, and the command is what the trial ran
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    for t in complete:
        last = [t.intermediate_values[step] for step in sorted(t.intermediate_values)][-3:]
        assert t.value == pytest.approx(sum(last) / len(last))
        assert t.user_attrs["command"].endswith(f"--learning-rate {t.params['learning-rate']}")
    assert (folder / "trials.csv").read_text().count("\n") == 7
    for figure in ("optimization_history.png", "param_importances.png"):
        assert (folder / figure).stat().st_size > 5000

    best = study.best_trial
    printed = result.stdout.split("rerun it from the repository root:\n")[1].splitlines()[0]
    assert printed == best.user_attrs["command"] and printed.startswith("python algos/c51.py --env-id CartPole-v1 ")
    rerun = tmp_path / "rerun"
    rerun.mkdir()
    words = shlex.split(printed)
    rerun_result = subprocess.run(
        [sys.executable, str(REPO / words[1]), *words[2:]], cwd=rerun, env=ENV, capture_output=True, text=True, timeout=300
    )
    assert rerun_result.returncode == 0, rerun_result.stderr[-2000:]
    # same flags, same seed: the rerun gives the trial's evaluations
    greedy = [float(line.split("greedy_return=")[1]) for line in rerun_result.stdout.splitlines() if "greedy_return=" in line]
    assert greedy == [best.intermediate_values[step] for step in sorted(best.intermediate_values)]
    return study


def test_two_workers_on_one_journal_file_sweep_six_trials_prune_and_print_a_command_that_reruns(tmp_path):
    check_sweep_of_six_trials(tmp_path)


def test_a_failing_trial_is_marked_failed_with_its_last_lines_and_a_worker_stops_after_three_in_a_row(tmp_path):
    # a batch larger than the buffer: every trial's run stops at its flag check
    (tmp_path / "space.toml").write_text("[batch-size]\nchoices = [5000]\n")
    result = sweep(
        tmp_path,
        "--algo",
        "qrdqn",
        "--env-id",
        "CartPole-v1",
        "--trials",
        "2",
        "--space",
        "space.toml",
        "--fixed-flags=--total-timesteps 2000 --buffer-size 1000",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    # failed trials do not count toward --trials 2: the worker replaces them until three have failed in a row
    assert "worker 0: stopped after 3 failed trials in a row (the last: trial 2" in result.stdout
    assert "3 trials, 0 complete, 0 pruned, 3 failed (0 interrupted), 0 running" in result.stdout
    study = journal_study(tmp_path / "sweeps/qrdqn__CartPole-v1/journal.log", "qrdqn__CartPole-v1")
    assert len(study.trials) == 3
    for trial in study.trials:
        assert trial.state == TrialState.FAIL
        assert "--batch-size (5000) is larger than --buffer-size (1000)" in trial.user_attrs["last_output"]
    # the same study with other fixed flags would mix two sweeps
    other = sweep(
        tmp_path,
        "--algo",
        "qrdqn",
        "--env-id",
        "CartPole-v1",
        "--trials",
        "3",
        "--space",
        "space.toml",
        "--fixed-flags=--total-timesteps 3000",
    )
    assert (
        other.returncode != 0 and "was started with --fixed-flags '--total-timesteps 2000 --buffer-size 1000'" in other.stderr
    )


def test_failed_trials_are_replaced_until_the_study_holds_trials_complete_ones_with_the_random_sampler(tmp_path):
    # half the batch sizes fail the run's flag check; the random sampler's seed 6 draws 5000, 5000, 64, 5000, 64
    (tmp_path / "space.toml").write_text("[batch-size]\nchoices = [5000, 64]\n")
    flags = (
        "--fixed-flags=--total-timesteps 1500 --learning-starts 500 --eval-interval 500 --eval-episodes 1 --buffer-size 1000"
    )
    result = sweep(
        tmp_path,
        *("--algo", "qrdqn", "--env-id", "CartPole-v1", "--trials", "2", "--space", "space.toml"),
        *("--sampler", "random", "--seed", "6", flags),
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    study = journal_study(tmp_path / "sweeps/qrdqn__CartPole-v1/journal.log", "qrdqn__CartPole-v1")
    assert [(t.params["batch-size"], t.state) for t in study.trials] == [
        (5000, TrialState.FAIL),
        (5000, TrialState.FAIL),
        (64, TrialState.COMPLETE),
        (5000, TrialState.FAIL),
        (64, TrialState.COMPLETE),
    ]
    assert "5 trials, 2 complete, 0 pruned, 3 failed (0 interrupted), 0 running" in result.stdout
    assert "in a row" not in result.stdout  # two failures in a row do not stop the worker


def test_each_sampler_is_built_as_asked_and_a_bad_one_stops_with_a_message(tmp_path):
    sweep_module = load_script("scripts/sweep.py")
    tpe = sweep_module.make_sampler(sweep_module.Args(sampler="tpe", sampler_startup_trials=4), 0)
    assert isinstance(tpe, optuna.samplers.TPESampler) and tpe._n_startup_trials == 4 and not tpe._multivariate
    multivariate = sweep_module.make_sampler(sweep_module.Args(sampler="multivariate-tpe"), 0)
    assert isinstance(multivariate, optuna.samplers.TPESampler) and multivariate._multivariate
    assert multivariate._n_startup_trials == 10  # Optuna's default
    random_sampler = sweep_module.make_sampler(sweep_module.Args(sampler="random", seed=6), 1)
    assert isinstance(random_sampler, optuna.samplers.RandomSampler)
    assert random_sampler._rng.rng.random() == optuna.samplers.RandomSampler(seed=7)._rng.rng.random()  # worker 1: seed + 1
    for name in ("tpe", "multivariate-tpe", "random"):  # each proposes flags of a built-in space, TPE past its startup trial
        sampler = sweep_module.make_sampler(sweep_module.Args(sampler=name, sampler_startup_trials=1, seed=0), 0)
        study = optuna.create_study(sampler=sampler, direction="maximize")
        study.optimize(lambda trial: len(sweep_module.suggest(trial, sweep_module.SPACES["qrdqn"])), n_trials=3)
        assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 3
        assert all(t.params.keys() == sweep_module.SPACES["qrdqn"].keys() for t in study.trials)
    bad = sweep(tmp_path, "--sampler", "cmaes")
    assert bad.returncode != 0 and "cmaes" in bad.stderr and "multivariate-tpe" in bad.stderr
    negative = sweep(tmp_path, "--sampler-startup-trials", "-1")
    assert negative.returncode != 0 and "error: --sampler-startup-trials (-1) must be >= 0" in negative.stderr
    assert not (tmp_path / "sweeps").exists()


def test_ctrl_c_stops_the_sweep_cleanly_marks_the_trial_interrupted_and_the_same_command_completes_the_study(tmp_path):
    (tmp_path / "space.toml").write_text(LEARNING_RATE_SPACE)
    command = [
        sys.executable,
        str(SWEEP),
        *("--algo", "qrdqn", "--env-id", "CartPole-v1", "--trials", "2", "--space", "space.toml"),
        f"--fixed-flags={CARTPOLE_RUN}",
    ]
    process = subprocess.Popen(
        command,
        cwd=tmp_path,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        # a shell that starts pytest in the background leaves SIGINT ignored, and children inherit that
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    for line in process.stdout:
        if line.startswith("trial 0: python"):
            break
    folder = tmp_path / "sweeps/qrdqn__CartPole-v1"
    log = folder / "trial_0000/log.txt"
    deadline = time.time() + 120
    # wait until the run is training (its first evaluation), not for a fixed time: a slow start
    # would otherwise take the signal before the run's handler is installed
    while not (log.exists() and "global_step=" in log.read_text()):
        assert time.time() < deadline and process.poll() is None, "the trial never reached its first evaluation"
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C does: the whole foreground group
    output = process.stdout.read()
    assert process.wait(timeout=120) == 130, output
    assert "the same command continues the study qrdqn__CartPole-v1" in output
    (interrupted,) = journal_study(folder / "journal.log", "qrdqn__CartPole-v1").trials
    assert interrupted.state == TrialState.FAIL  # nothing left running
    # the interrupted run saved its model and checkpoint, and the trial says where
    (run_dir,) = (folder / "trial_0000/runs").iterdir()
    assert (run_dir / "checkpoint.pt").exists() and (run_dir / "qrdqn.pt").exists()
    assert interrupted.user_attrs["interrupted"] is True
    assert interrupted.user_attrs["checkpoint"] == str((run_dir / "checkpoint.pt").resolve())
    report = sweep(tmp_path, "--algo", "qrdqn", "--env-id", "CartPole-v1", "--report")
    assert report.returncode == 0 and "1 trials, 0 complete, 0 pruned, 1 failed (1 interrupted), 0 running" in report.stdout
    header, row = (folder / "trials.csv").read_text().splitlines()
    assert header.startswith("number,state,interrupted,") and header.endswith(",command,checkpoint")
    assert row.startswith("0,FAIL,yes,") and row.endswith(str((run_dir / "checkpoint.pt").resolve()))

    # the interrupted trial does not count: the same command runs two trials more
    again = subprocess.run(command, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert "0 trials so far" in again.stdout and "2 to go on 1 worker(s) here" in again.stdout
    trials = journal_study(folder / "journal.log", "qrdqn__CartPole-v1").trials
    assert [t.state for t in trials[1:]] == [TrialState.COMPLETE, TrialState.COMPLETE]  # the median pruner's 5 startup
    assert "3 trials, 2 complete, 0 pruned, 1 failed (1 interrupted), 0 running" in again.stdout


@pytest.mark.parametrize(
    "space, message",
    [
        pytest.param(None, "--space missing.toml: no such file", id="missing"),
        pytest.param(
            "[learning-rat]\nlow = 1e-4\nhigh = 1e-3\n",
            "c51.py has no flag --learning-rat; closest: 'learning-rate'",
            id="unknown_flag",
        ),
        pytest.param("[gamma]\nlow = 0.99\nhigh = 0.9\n", "[gamma]: needs low < high, or choices", id="empty_range"),
        pytest.param(
            "[gamma]\nvalues = [0.9]\n", "[gamma]: give low and high (with log or step), or choices", id="unknown_key"
        ),
        pytest.param("[gamma\n", "is not valid TOML", id="not_toml"),
    ],
)
def test_bad_spaces_stop_before_any_trial(tmp_path, space, message):
    if space is not None:
        (tmp_path / "missing.toml").write_text(space)
    result = sweep(tmp_path, "--algo", "c51", "--env-id", "CartPole-v1", "--space", "missing.toml")
    assert result.returncode != 0 and message in result.stderr
    assert not (tmp_path / "sweeps").exists()


@pytest.mark.parametrize("algo", ["c51", "os_c51", "qrdqn", "iqn", "fqf"])
def test_each_built_in_space_samples_only_flags_its_script_has(algo, monkeypatch):
    sweep_module = load_script("scripts/sweep.py")
    names = sweep_module.flag_names(algo)
    assert sweep_module.load_space(sweep_module.Args(algo=algo), names) == sweep_module.SPACES[algo]
    assert set(sweep_module.SPACES[algo]) <= names
    monkeypatch.setitem(sweep_module.SPACES, algo, {**sweep_module.SPACES[algo], "no-such-flag": {"choices": [1, 2]}})
    with pytest.raises(
        SystemExit, match=f"the built-in space of {algo} .SPACES. names --no-such-flag, which {algo}.py has no more"
    ):
        sweep_module.load_space(sweep_module.Args(algo=algo), names)


def test_bad_fixed_flags_stop_before_any_trial(tmp_path):
    result = sweep(tmp_path, "--algo", "c51", "--fixed-flags=--no-such-flag 3")
    assert result.returncode != 0 and "--fixed-flags '--no-such-flag 3' are not flags of c51.py" in result.stderr
    assert not (tmp_path / "sweeps").exists()


def test_report_on_a_study_that_does_not_exist_says_so_and_leaves_nothing_behind(tmp_path):
    result = sweep(tmp_path, "--algo", "c51", "--env-id", "CartPole-v1", "--report")
    journal = Path("sweeps") / "c51__CartPole-v1" / "journal.log"
    assert (
        result.returncode == 1
        and f"error: no study c51__CartPole-v1: the journal file {journal} does not exist" in result.stderr
    )
    assert not (tmp_path / "sweeps").exists()


def check_grid(tmp_path: Path, storage: str) -> None:
    """reproduce_thesis.py's grid of 2 algorithms x 2 seeds on 2 workers: 4 runs, none twice; run again, it is done."""
    command = [
        sys.executable,
        str(REPRODUCE),
        "--algos",
        "c51",
        "qrdqn",
        "--seeds",
        "1",
        "2",
        "--total-timesteps",
        "1500",
        "--jobs",
        "2",
        "--storage",
        storage,
        "--out-dir",
        "out",
    ]
    result = subprocess.run(command, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    logs = sorted(path.name for path in (tmp_path / "out/logs").iterdir())
    assert logs == ["c51__seed1.log", "c51__seed2.log", "qrdqn__seed1.log", "qrdqn__seed2.log"]
    runs = sorted("__".join(path.name.split("__")[1:3]) for path in (tmp_path / "out/runs").iterdir())
    assert runs == ["c51__1", "c51__2", "qrdqn__1", "qrdqn__2"]  # each run exactly once
    assert sum(": done in " in line for line in result.stdout.splitlines()) == 4
    assert (tmp_path / "out/learning_curves.png").exists()
    again = subprocess.run(command, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "is done: every run has finished" in again.stdout
    assert len(list((tmp_path / "out/runs").iterdir())) == 4


def test_the_thesis_grid_on_a_journal_file_runs_each_run_exactly_once(tmp_path):
    check_grid(tmp_path, str(tmp_path / "grid.log"))


# --- PostgreSQL: a throwaway server ------------------------------------------------------------
