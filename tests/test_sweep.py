"""Tests of scripts/sweep.py and reproduce_thesis.py --storage, with the real engines: Optuna's journal file,
a throwaway PostgreSQL server, and real training runs of the scripts."""

import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import optuna
import pytest
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState

REPO = Path(__file__).resolve().parents[1]
SWEEP = REPO / "scripts" / "sweep.py"
REPRODUCE = REPO / "scripts" / "reproduce_thesis.py"
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
#: c51.py on CartPole-v1 for 4,000 steps with a greedy evaluation every 500: a trial of a few seconds
CARTPOLE_FLAGS = (
    "--fixed-flags=--total-timesteps 4000 --learning-starts 1000 --eval-interval 500 --eval-episodes 2 "
    "--batch-size 64 --train-frequency 2 --target-network-frequency 250 --exploration-fraction 0.16 "
    "--end-e 0.04 --n-atoms 51"
)
#: half the trials cannot learn (learning rate 0): the pruner has something to cut
LEARNING_RATE_SPACE = "[learning-rate]\nchoices = [0.0023, 0.0]\n"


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
    assert pruned and all(t.params["learning-rate"] == 0.0 for t in pruned)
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


def test_a_failing_trial_is_marked_failed_with_its_last_lines_and_the_sweep_goes_on(tmp_path):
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
    assert "2 trials, 0 complete, 0 pruned, 2 failed" in result.stdout
    study = journal_study(tmp_path / "sweeps/qrdqn__CartPole-v1/journal.log", "qrdqn__CartPole-v1")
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


def test_ctrl_c_stops_the_sweep_cleanly_and_the_study_stays_valid(tmp_path):
    process = subprocess.Popen(
        [
            sys.executable,
            str(SWEEP),
            "--algo",
            "qrdqn",
            "--env-id",
            "BlowOut-v0",
            "--trials",
            "3",
            "--fixed-flags=--total-timesteps 50000 --eval-interval 1000 --eval-episodes 1",
        ],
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
    log = tmp_path / "sweeps/qrdqn__BlowOut-v0/trial_0000/log.txt"
    deadline = time.time() + 120
    # wait until the run is training (its first evaluation), not for a fixed time: a slow start
    # would otherwise take the signal before the run's handler is installed
    while not (log.exists() and "global_step=" in log.read_text()):
        assert time.time() < deadline and process.poll() is None, "the trial never reached its first evaluation"
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C does: the whole foreground group
    output = process.stdout.read()
    assert process.wait(timeout=120) == 130, output
    assert "the same command continues the study qrdqn__BlowOut-v0" in output
    study = journal_study(tmp_path / "sweeps/qrdqn__BlowOut-v0/journal.log", "qrdqn__BlowOut-v0")
    assert [t.state for t in study.trials] == [TrialState.FAIL]  # nothing left running
    # the interrupted run saved its model and checkpoint
    (run_dir,) = (tmp_path / "sweeps/qrdqn__BlowOut-v0/trial_0000/runs").iterdir()
    assert (run_dir / "checkpoint.pt").exists() and (run_dir / "qrdqn.pt").exists()
    report = sweep(tmp_path, "--algo", "qrdqn", "--env-id", "BlowOut-v0", "--report")
    assert report.returncode == 0 and "1 trials, 0 complete, 0 pruned, 1 failed, 0 running" in report.stdout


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


def test_bad_fixed_flags_stop_before_any_trial(tmp_path):
    result = sweep(tmp_path, "--algo", "c51", "--fixed-flags=--no-such-flag 3")
    assert result.returncode != 0 and "--fixed-flags '--no-such-flag 3' are not flags of c51.py" in result.stderr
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


def postgres_bin() -> Path:
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"))
    if not found and shutil.which("initdb"):
        found = [Path(shutil.which("initdb"))]
    if not found:
        pytest.fail(
            "PostgreSQL is not installed (no initdb): these tests need a real server; on Debian or Ubuntu: "
            "apt install postgresql (.ci/run installs it)"
        )
    return found[-1].parent


@pytest.fixture(scope="module")
def postgres_url():
    """A PostgreSQL cluster in a temporary directory on a free port, as the postgres user when run as root."""
    bin_dir = postgres_bin()
    as_user = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
    folder = Path(tempfile.mkdtemp(prefix="sweep_pg_"))
    if os.geteuid() == 0:
        shutil.chown(folder, "postgres")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    data = folder / "data"
    subprocess.run(
        [*as_user, str(bin_dir / "initdb"), "-D", str(data), "--auth=trust", "-U", "postgres"], check=True, capture_output=True
    )
    subprocess.run(
        [
            *as_user,
            str(bin_dir / "pg_ctl"),
            "-D",
            str(data),
            "-w",
            "-l",
            str(folder / "log"),
            "-o",
            f"-p {port} -k {folder} -c listen_addresses=127.0.0.1",
            "start",
        ],
        check=True,
        capture_output=True,
    )
    try:
        for database in ("sweep", "grid"):
            subprocess.run(
                [*as_user, str(bin_dir / "createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "postgres", database],
                check=True,
                capture_output=True,
            )
        yield f"postgresql://postgres@127.0.0.1:{port}"
    finally:
        subprocess.run([*as_user, str(bin_dir / "pg_ctl"), "-D", str(data), "-m", "fast", "stop"], capture_output=True)
        shutil.rmtree(folder, ignore_errors=True)


def test_two_workers_sweep_against_a_real_postgresql_server(tmp_path, postgres_url):
    check_sweep_of_six_trials(tmp_path, "--storage", f"{postgres_url}/sweep")


def test_the_thesis_grid_on_postgresql_runs_each_run_exactly_once(tmp_path, postgres_url):
    check_grid(tmp_path, f"{postgres_url}/grid")
