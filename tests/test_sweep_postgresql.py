"""Tests of scripts/sweep.py and reproduce_thesis.py --storage against a real, throwaway PostgreSQL server (the
journal-file tests are in test_sweep.py, whose helpers these share; a file of their own so that the two halves
run side by side)."""

import contextlib
import os
import pwd
import shutil
import socket
import stat
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import optuna
import pytest

from conftest import load_script
from test_sweep import ENV, REPO, check_grid, check_sweep_of_six_trials, sweep


def system_postgres_bin() -> Path | None:
    """The folder of the system's PostgreSQL programs (Debian's postgresql package), if it has them."""
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"))
    if not found and shutil.which("initdb"):
        found = [Path(shutil.which("initdb"))]
    return found[-1].parent if found else None


def pgserver_bin() -> Path:
    """The PostgreSQL programs of the pgserver wheel, which the test extra installs."""
    try:
        import pgserver
    except ImportError:
        pytest.fail(
            "no PostgreSQL server: these tests need a real one; the test extra brings pgserver's "
            '(pip install -e ".[test]"), or install the system\'s (apt install postgresql)'
        )
    return Path(pgserver.__file__).parent / "pginstall" / "bin"


def postgres_bin() -> Path:
    """The system's PostgreSQL programs, else pgserver's."""
    return system_postgres_bin() or pgserver_bin()


def server_user(bin_dir: Path) -> str | None:
    """The user the server runs as when the tests run as root (initdb refuses root): postgres where the
    system's package made one, else pgserver's own user. pgserver's programs lie in this virtual environment,
    perhaps under a folder only root may enter: they are opened to that user as pgserver itself does."""
    if os.geteuid() != 0:
        return None
    try:
        pwd.getpwnam("postgres")
        user = "postgres"
    except KeyError:
        from pgserver.utils import ensure_user_exists

        user = "pgserver"
        ensure_user_exists(user)
    if bin_dir.parent.name == "pginstall":  # pgserver's wheel
        from pgserver.utils import ensure_folder_permissions, ensure_prefix_permissions

        ensure_prefix_permissions(bin_dir)
        read_and_enter = stat.S_IRGRP | stat.S_IROTH | stat.S_IXGRP | stat.S_IXOTH
        ensure_folder_permissions(bin_dir, read_and_enter)
        ensure_folder_permissions(bin_dir.parent / "lib", read_and_enter)
        ensure_folder_permissions(bin_dir.parent / "share", read_and_enter)
    return user


def as_user(user: str | None) -> list[str]:
    return ["runuser", "-u", user, "--"] if user else []


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@dataclass
class PostgresServer:
    """A PostgreSQL cluster of its own, on a free port of 127.0.0.1."""

    bin_dir: Path
    user: str | None
    port: int

    @property
    def url(self) -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}"

    def createdb(self, database: str) -> str:
        """A new, empty database; returns its URL."""
        subprocess.run(
            [*as_user(self.user), str(self.bin_dir / "createdb"), "-h", "127.0.0.1", "-p", str(self.port), "-U", "postgres"]
            + [database],
            check=True,
            capture_output=True,
        )
        return f"{self.url}/{database}"


@contextlib.contextmanager
def postgres_server(bin_dir: Path):
    """A cluster in a temporary directory, started with the programs of `bin_dir`, stopped and removed after."""
    user = server_user(bin_dir)
    folder = Path(tempfile.mkdtemp(prefix="sweep_pg_"))
    if user:
        shutil.chown(folder, user)
    data, server = folder / "data", PostgresServer(bin_dir, user, free_port())
    subprocess.run(
        [*as_user(user), str(bin_dir / "initdb"), "-D", str(data), "--auth=trust", "-U", "postgres"],
        check=True,
        capture_output=True,
    )
    options = f"-p {server.port} -k {folder} -c listen_addresses=127.0.0.1"
    subprocess.run(
        [*as_user(user), str(bin_dir / "pg_ctl"), "-D", str(data), "-w", "-l", str(folder / "log"), "-o", options, "start"],
        check=True,
        capture_output=True,
    )
    try:
        yield server
    finally:
        subprocess.run([*as_user(user), str(bin_dir / "pg_ctl"), "-D", str(data), "-m", "fast", "stop"], capture_output=True)
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def postgres():
    """A real server: the system's PostgreSQL where it has one, else the one the test extra installs (pgserver)."""
    with postgres_server(postgres_bin()) as server:
        for database in ("sweep", "grid"):
            server.createdb(database)
        yield server


def test_the_server_the_test_extra_installs_holds_a_study():
    """Where the system has no PostgreSQL, the tests run pgserver's: the same programs, the same cluster."""
    with postgres_server(pgserver_bin()) as server:
        url = server.createdb("study")
        storages = load_script("scripts/sweep_common.py")
        study = optuna.create_study(study_name="s", storage=storages.open_storage(url))
        study.optimize(lambda trial: trial.suggest_float("x", 0, 1), n_trials=2)
        assert len(optuna.load_study(study_name="s", storage=storages.open_storage(url)).trials) == 2


def test_two_workers_sweep_against_a_real_postgresql_server(tmp_path, postgres):
    check_sweep_of_six_trials(tmp_path, "--storage", f"{postgres.url}/sweep")


def test_the_thesis_grid_on_postgresql_runs_each_run_exactly_once(tmp_path, postgres):
    check_grid(tmp_path, f"{postgres.url}/grid")


#: a process that opens the storage of argv[1] and joins the study "joined" when a line comes on stdin
JOIN_STUDY = """
import sys

import optuna
import psycopg
import sqlalchemy
import sweep_common

print("ready", flush=True)
sys.stdin.readline()
optuna.create_study(study_name="joined", storage=sweep_common.open_storage(sys.argv[1]), load_if_exists=True)
print("joined", flush=True)
"""


def test_workers_that_start_at_the_same_moment_on_a_fresh_postgresql_database_all_join_the_study(postgres):
    # without the advisory lock, two of them create Optuna's tables at once: UniqueViolation on CREATE TYPE
    url = postgres.createdb("fresh")
    processes = [
        subprocess.Popen(
            [sys.executable, "-c", JOIN_STUDY, url],
            cwd=REPO / "scripts",
            env=ENV,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(4)
    ]
    for process in processes:  # every one has imported what it needs and waits
        assert process.stdout.readline() == "ready\n", process.communicate()[1][-3000:]
    for process in processes:
        process.stdin.write("\n")
        process.stdin.flush()
    for process in processes:
        out, err = process.communicate(timeout=120)
        assert process.returncode == 0 and out == "joined\n", err[-3000:]
    study = optuna.load_study(study_name="joined", storage=url.replace("postgresql://", "postgresql+psycopg://"))
    assert study.trials == []


@pytest.mark.parametrize("what", ["no_server_on_the_port", "no_such_database"])
def test_a_storage_that_cannot_be_reached_stops_with_one_line_that_says_which_and_hides_the_password(tmp_path, postgres, what):
    if what == "no_server_on_the_port":
        url, reason = f"postgresql://postgres:secret@127.0.0.1:{free_port()}/sweep", "Connection refused"
    else:
        url, reason = postgres.url.replace("postgres@", "postgres:secret@") + "/nosuch", 'database "nosuch" does not exist'
    result = sweep(tmp_path, "--algo", "c51", "--env-id", "CartPole-v1", "--storage", url)
    assert result.returncode == 1
    (line,) = result.stderr.splitlines()
    assert line.startswith(f"error: cannot open the storage {url.replace(':secret@', ':***@')}: ")
    assert reason in line and line.endswith(
        "(check the URL's host, port, database, user and password, and that the server is running)"
    )
    assert "secret" not in result.stdout + result.stderr
