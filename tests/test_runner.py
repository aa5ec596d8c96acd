"""How the benchmark harnesses and the thesis grid run training jobs (scripts/analysis_common.py): each job's command
line and output in its log, one OpenMP thread unless told otherwise, several jobs at a time with results in order."""

import sys
import threading
import time

from conftest import load_script

common = load_script("scripts/analysis_common.py")


def test_a_job_logs_its_command_and_output_on_one_openmp_thread(tmp_path):
    command = [sys.executable, "-c", "import os, sys; print('threads', os.environ['OMP_NUM_THREADS']); sys.exit(3)"]
    code, seconds = common.run_logged(command, tmp_path, tmp_path / "log.txt")
    assert code == 3 and seconds > 0
    first, second = (tmp_path / "log.txt").read_text().splitlines()
    assert first.startswith("$ ") and first.endswith("sys.exit(3)'")
    assert second == "threads 1"


def test_a_job_runs_in_its_folder_with_the_environment_it_is_given(tmp_path):
    command = [sys.executable, "-c", "import os; print(os.getcwd(), os.environ.get('OMP_NUM_THREADS'))"]
    code, _ = common.run_logged(command, tmp_path, tmp_path / "log.txt", env={"PATH": "/usr/bin:/bin"})
    assert code == 0
    assert (tmp_path / "log.txt").read_text().splitlines()[1] == f"{tmp_path} None"


def test_jobs_run_side_by_side_and_their_results_come_in_order():
    all_started = threading.Barrier(3, timeout=60)  # broken unless the three jobs run at once

    def job(seconds: float) -> float:
        all_started.wait()
        time.sleep(seconds)
        return seconds

    assert list(common.in_parallel(job, [0.3, 0.1, 0.2], jobs=3)) == [0.3, 0.1, 0.2]
