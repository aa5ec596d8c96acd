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
#: a run on CartPole-v1 for 3,000 steps with a greedy evaluation every 500: a trial of a few seconds
CARTPOLE_RUN = (
    "--total-timesteps 3000 --learning-starts 1000 --eval-interval 500 --eval-episodes 2 "
    "--batch-size 64 --train-frequency 2 --target-network-frequency 250 --exploration-fraction 0.16 --end-e 0.04"
)
#: the same run of c51.py
CARTPOLE_FLAGS = f"--fixed-flags={CARTPOLE_RUN} --n-atoms 51"
#: half the trials cannot learn (a learning rate of 1e-9 moves no weight in these few steps): the pruner has
#: something to cut. The fade of a margin loss these runs do not have (no --demo-margin) makes each trial's flags its
#: own (a repeat would not run) while the trials of one learning rate learn alike
LEARNING_RATE_SPACE = "[demo-margin-fade]\nlow = 0.1\nhigh = 1.0\n\n[learning-rate]\nchoices = [0.0023, 1e-9]\n"


def sweep(cwd: Path, *flags: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SWEEP), *flags], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout
    )


def journal_study(path: Path, name: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=JournalStorage(JournalFileBackend(str(path))))


def storage_of(storage: str):
    """What the scripts' `--storage` names, for Optuna here: a PostgreSQL URL with psycopg's driver, or a journal file."""
    if storage.startswith("postgresql://"):
        return storage.replace("postgresql://", "postgresql+psycopg://")
    return JournalStorage(JournalFileBackend(storage))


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
        "10",  # TPE's first trials at random: 0.0023 twice, then 1e-9 three times in four
        "--pruner-startup-trials",
        "1",
        CARTPOLE_FLAGS,
        *storage_flags,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    folder = tmp_path / "sweeps" / "c51__CartPole-v1"
    storage = storage_of(storage_flags[1] if storage_flags else str(folder / "journal.log"))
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
    # failed trials do not count toward --trials 2: the worker replaces them until three have failed in a row, and
    # the sweep, short of its trials, says so in one line and exits non-zero
    assert result.returncode == 1, result.stdout[-3000:] + result.stderr[-3000:]
    assert result.stderr.splitlines()[-1] == (
        "error: the study qrdqn__CartPole-v1 holds 0 of the 2 trials asked for (complete, pruned or running): 2 missing, "
        "as worker 0 stopped after 3 failed trials in a row (the last: trial 2, its output in its log.txt)"
    )
    assert "3 trials, 0 complete, 0 pruned, 3 failed (0 interrupted), 0 running" in result.stdout
    # each failed trial is the run's own error line, not a traceback
    error = "error: --batch-size (5000) is larger than --buffer-size (1000): lower the batch size or enlarge the buffer."
    assert [line for line in result.stdout.splitlines() if "failed: " in line] == [
        f"trial {n} failed: exit status 1: {error}" for n in range(3)
    ]
    assert "Traceback" not in result.stdout + result.stderr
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


def test_failed_trials_are_replaced_and_repeated_flags_are_not_run_until_the_study_holds_its_trials(tmp_path):
    # a third of the batch sizes fail the run's flag check; the random sampler's seed 18 draws 32, 5000, 5000, 32, 32, 64
    (tmp_path / "space.toml").write_text("[batch-size]\nchoices = [5000, 32, 64]\n")
    flags = (
        "--fixed-flags=--total-timesteps 1500 --learning-starts 500 --eval-interval 500 --eval-episodes 1 --buffer-size 1000"
    )
    result = sweep(
        tmp_path,
        *("--algo", "qrdqn", "--env-id", "CartPole-v1", "--trials", "2", "--space", "space.toml"),
        *("--sampler", "random", "--seed", "18", flags),
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    folder = tmp_path / "sweeps/qrdqn__CartPole-v1"
    study = journal_study(folder / "journal.log", "qrdqn__CartPole-v1")
    assert [(t.params["batch-size"], t.state, t.user_attrs.get("repeats")) for t in study.trials] == [
        (32, TrialState.COMPLETE, None),
        (5000, TrialState.FAIL, None),
        (5000, TrialState.FAIL, None),  # a failed trial's flags are tried again: two failures in a row go on
        (32, TrialState.FAIL, 0),  # trial 0's flags: not run again
        (32, TrialState.FAIL, 0),
        (64, TrialState.COMPLETE, None),
    ]
    assert sorted(path.name for path in folder.glob("trial_*")) == ["trial_0000", "trial_0001", "trial_0002", "trial_0005"]
    assert "trial 3: the flags of trial 0, not run again" in result.stdout
    assert (
        "6 trials, 2 complete, 0 pruned, 4 failed (0 interrupted), 0 running; 2 repeated the flags of another" in result.stdout
    )
    assert (folder / "trials.csv").read_text().splitlines()[4].startswith("3,FAIL,,0,")


def test_a_space_with_no_flags_left_is_not_run_again_by_two_workers_and_the_short_study_exits_with_one_line(tmp_path):
    # one flag set in all: the first trial runs it, every later proposal on either worker repeats it (while it runs
    # or after), and each worker stops after 10 repeats in a row
    (tmp_path / "space.toml").write_text("[batch-size]\nchoices = [64]\n")
    result = sweep(
        tmp_path,
        *("--algo", "qrdqn", "--env-id", "CartPole-v1", "--trials", "2", "--workers", "2", "--space", "space.toml"),
        "--fixed-flags=--total-timesteps 1000 --learning-starts 500 --eval-interval 500 --eval-episodes 1 --buffer-size 1000",
    )
    assert result.returncode == 1, result.stdout[-3000:] + result.stderr[-3000:]
    line = result.stderr.splitlines()[-1]
    assert "Traceback" not in result.stdout + result.stderr
    stopped = "stopped after 10 proposals in a row of flags the study has run (its space has few or none left)"
    assert line.startswith(
        "error: the study qrdqn__CartPole-v1 holds 1 of the 2 trials asked for (complete, pruned or running): 1 missing, "
    )
    assert line.count(stopped) == 2 and f"worker 0 {stopped}" in line and f"worker 1 {stopped}" in line
    folder = tmp_path / "sweeps/qrdqn__CartPole-v1"
    trials = journal_study(folder / "journal.log", "qrdqn__CartPole-v1").trials
    (ran,) = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(trials) == 21 and all(t.user_attrs["repeats"] == ran.number for t in trials if t is not ran)
    assert [path.name for path in folder.glob("trial_*")] == [f"trial_{ran.number:04d}"]


def test_each_sampler_is_built_as_asked_and_a_bad_one_stops_with_a_message(tmp_path):
    sweep_module = load_script("scripts/sweep.py")
    tpe = sweep_module.make_sampler(sweep_module.Args(sampler="tpe", sampler_startup_trials=4))
    assert isinstance(tpe, optuna.samplers.TPESampler) and tpe._n_startup_trials == 4 and not tpe._multivariate
    multivariate = sweep_module.make_sampler(sweep_module.Args(sampler="multivariate-tpe"))
    assert isinstance(multivariate, optuna.samplers.TPESampler) and multivariate._multivariate
    assert multivariate._n_startup_trials == 10  # Optuna's default
    assert isinstance(sweep_module.make_sampler(sweep_module.Args(sampler="random")), optuna.samplers.RandomSampler)
    for name in ("tpe", "multivariate-tpe", "random"):  # each proposes flags of a built-in space, TPE past its startup trial
        sampler = sweep_module.make_sampler(sweep_module.Args(sampler=name, sampler_startup_trials=1, seed=0))
        study = optuna.create_study(sampler=sampler, direction="maximize")
        study.optimize(lambda trial: len(sweep_module.suggest(trial, sweep_module.SPACES["qrdqn"])), n_trials=3)
        assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 3
        assert all(t.params.keys() == sweep_module.SPACES["qrdqn"].keys() for t in study.trials)
    bad = sweep(tmp_path, "--sampler", "cmaes")
    assert bad.returncode != 0 and "cmaes" in bad.stderr and "multivariate-tpe" in bad.stderr
    negative = sweep(tmp_path, "--sampler-startup-trials", "-1")
    assert negative.returncode != 0 and "error: --sampler-startup-trials (-1) must be >= 0" in negative.stderr
    assert not (tmp_path / "sweeps").exists()


def interrupt_in_training(command: list[str], cwd: Path, trial: int, group: bool) -> str:
    """Start the sweep `command`, and once trial `trial`'s run is training (its first evaluation), SIGINT: to the
    whole process group, as a terminal's Ctrl-C, or to the sweep's process alone. Its exit status is 130; its output."""
    process = subprocess.Popen(
        command,
        cwd=cwd,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        # a shell that starts pytest in the background leaves SIGINT ignored, and children inherit that
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    for line in process.stdout:
        if line.startswith(f"trial {trial}: python"):
            break
    log = cwd / f"sweeps/c51__CartPole-v1/trial_{trial:04d}/log.txt"
    deadline = time.time() + 120
    # wait until the run is training, not for a fixed time: a slow start would otherwise take the signal before the
    # run's handler is installed
    while not (log.exists() and "global_step=" in log.read_text()):
        assert time.time() < deadline and process.poll() is None, "the trial never reached its first evaluation"
        time.sleep(0.2)
    if group:
        os.killpg(process.pid, signal.SIGINT)
    else:
        os.kill(process.pid, signal.SIGINT)
    output = process.stdout.read()
    assert process.wait(timeout=120) == 130, output
    assert "the same command continues the study c51__CartPole-v1" in output
    return output


def test_ctrl_c_to_the_sweep_or_its_group_keeps_each_run_and_a_resumed_seeded_study_repeats_no_trial(tmp_path):
    # a continuous space: two trials with the same flags can only come from a sampler that starts its sequence again
    (tmp_path / "space.toml").write_text("[learning-rate]\nlow = 1e-4\nhigh = 3e-3\nlog = true\n")
    command = [
        sys.executable,
        str(SWEEP),
        *("--algo", "c51", "--env-id", "CartPole-v1", "--trials", "2", "--space", "space.toml"),
        *("--sampler", "random", "--seed", "7", CARTPOLE_FLAGS),
    ]
    folder = tmp_path / "sweeps/c51__CartPole-v1"
    # trial 0 completes; trial 1 is stopped by SIGINT to the sweep alone, which its workers pass on to the run at once
    interrupt_in_training(command, tmp_path, trial=1, group=False)
    # the same command goes on with trial 2, stopped by SIGINT to the whole group (the run gets it only once)
    interrupt_in_training(command, tmp_path, trial=2, group=True)
    trials = journal_study(folder / "journal.log", "c51__CartPole-v1").trials
    assert [t.state for t in trials] == [TrialState.COMPLETE, TrialState.FAIL, TrialState.FAIL]  # nothing left running
    checkpoints = []
    for t in trials[1:]:  # each interrupted run saved its model and checkpoint, and the trial says where
        (run_dir,) = (folder / f"trial_{t.number:04d}/runs").iterdir()
        assert (run_dir / "checkpoint.pt").exists() and (run_dir / "c51.pt").exists()
        assert "stopped by SIGINT at step" in (folder / f"trial_{t.number:04d}/log.txt").read_text()
        assert t.user_attrs["interrupted"] is True
        checkpoints.append(str((run_dir / "checkpoint.pt").resolve()))
        assert t.user_attrs["checkpoint"] == checkpoints[-1]
    report = sweep(tmp_path, "--algo", "c51", "--env-id", "CartPole-v1", "--report")
    assert report.returncode == 0 and "3 trials, 1 complete, 0 pruned, 2 failed (2 interrupted), 0 running" in report.stdout
    header, *rows = (folder / "trials.csv").read_text().splitlines()
    assert header.startswith("number,state,interrupted,") and header.endswith(",command,checkpoint")
    for row, checkpoint in zip(rows[1:], checkpoints):
        assert row.split(",")[1:3] == ["FAIL", "yes"] and row.endswith(checkpoint)

    # the interrupted trials do not count: the same command runs one trial more, with flags of its own
    again = subprocess.run(command, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert "1 trials so far" in again.stdout and "1 to go on 1 worker(s) here" in again.stdout
    trials = journal_study(folder / "journal.log", "c51__CartPole-v1").trials
    assert [t.state for t in trials] == [TrialState.COMPLETE, TrialState.FAIL, TrialState.FAIL, TrialState.COMPLETE]
    assert trials[3].params != trials[0].params
    # seeded, each trial's flags are those a fresh study with the same seed proposes for it, stops and resumes aside
    sweep_module = load_script("scripts/sweep.py")
    fresh = optuna.create_study(sampler=sweep_module.make_sampler(sweep_module.Args(sampler="random", seed=7)))
    for t in trials:
        proposal = fresh.ask()
        sweep_module.suggest(proposal, {"learning-rate": {"low": 1e-4, "high": 3e-3, "log": True}})
        fresh.tell(proposal, 0.0)
        assert proposal.params == t.params


@pytest.mark.parametrize("where", ["journal_under_a_file", "journal_is_a_folder", "out_dir_under_a_file"])
def test_a_path_that_cannot_be_written_stops_with_one_line_that_names_it(tmp_path, where):
    (tmp_path / "a_file").write_text("")
    (tmp_path / "a_folder").mkdir()
    flags, message = {
        "journal_under_a_file": (
            ["--storage", "a_file/journal.log"],
            "error: cannot write the journal file a_file/journal.log: a_file is not a folder",
        ),
        "journal_is_a_folder": (["--storage", "a_folder"], "error: cannot write the journal file a_folder: Is a directory"),
        "out_dir_under_a_file": (
            ["--out-dir", "a_file/sweeps"],
            "error: cannot write in a_file/sweeps/c51__CartPole-v1 (of --out-dir): a_file is not a folder",
        ),
    }[where]
    result = sweep(tmp_path, "--algo", "c51", "--env-id", "CartPole-v1", *flags)
    assert result.returncode == 1 and result.stderr.splitlines() == [message]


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
        "600",
        "--jobs",
        "2",
        "--storage",
        storage,
        "--out-dir",
        "out",
        "--reference",  # the best schedule's return, searched in 6 s (test_analysis.py searches it)
        "97.38",
    ]
    result = subprocess.run(command, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    logs = sorted(path.name for path in (tmp_path / "out/logs").iterdir())
    assert logs == ["c51__seed1.log", "c51__seed2.log", "qrdqn__seed1.log", "qrdqn__seed2.log"]
    runs = sorted("__".join(path.name.split("__")[1:3]) for path in (tmp_path / "out/runs").iterdir())
    assert runs == ["c51__1", "c51__2", "qrdqn__1", "qrdqn__2"]  # each run exactly once
    assert sum(": done in " in line for line in result.stdout.splitlines()) == 4
    assert (tmp_path / "out/learning_curves.png").exists()
    # the study holds each run once: any other trial drew a run already taken, and did not run it
    study = optuna.load_study(study_name="thesis__BlowOut-v0__600", storage=storage_of(storage))
    complete = sorted((t.params["algo"], t.params["seed"]) for t in study.trials if t.state == TrialState.COMPLETE)
    assert complete == [("c51", 1), ("c51", 2), ("qrdqn", 1), ("qrdqn", 2)]
    others = [t for t in study.trials if t.state != TrialState.COMPLETE]
    assert all(t.state == TrialState.PRUNED and "repeats" in t.user_attrs for t in others)
    summary = "4 of 4 runs done, each by one trial" + (
        f"; {len(others)} more trials drew a run already taken and were pruned without running" if others else ""
    )
    assert f"the grid of study thesis__BlowOut-v0__600: {summary}" in result.stdout
    again = subprocess.run(command, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and f"is done: every run has finished ({summary})" in again.stdout
    assert len(list((tmp_path / "out/runs").iterdir())) == 4


def test_the_thesis_grid_on_a_journal_file_runs_each_run_exactly_once(tmp_path):
    check_grid(tmp_path, str(tmp_path / "grid.log"))


# --- PostgreSQL: a throwaway server ------------------------------------------------------------
