"""Environment instances in worker processes (envs/workers.py), on real FMUs: the shipped models, and Faulty
(tests/fmus/Faulty), which really dies of a segmentation fault, or computes forever, on the step its input
`press` has been on for the `crash_at`-th (`hang_at`-th) time, or in its initialization (`crash_at_start`)."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import envs  # noqa: F401  (registers the environments)
from algo_contract import check_interrupt_and_resume
from conftest import load_script
from envs import make_env, make_vector_env
from envs.build import fmu_path
from envs.vector import InProcessVectorEnv
from envs.workers import ProcessVectorEnv, WorkerLost

TESTS_DIR = Path(__file__).parent
ROOT = TESTS_DIR.parent


@pytest.fixture(scope="session")
def faulty_fmu() -> Path:
    return fmu_path("Faulty", models_dir=TESTS_DIR / "fmus")


def faulty_description(folder: Path, faulty_fmu: Path, **parameters: float) -> str:
    """A description file for FMU-v0: observe the presses, act with the button, lose one a press."""
    path = folder / "faulty.toml"
    table = "\n".join(f"{name} = {value}" for name, value in parameters.items())
    path.write_text(
        textwrap.dedent(f"""\
            fmu = "{faulty_fmu}"
            step_size = 1.0
            max_episode_steps = 20
            [[observations]]
            name = "presses"
            [actions]
            inputs = ["press"]
            values = [[0.0], [1.0]]
            [reward]
            presses = -0.1
            [parameters]
            """)
        + table
        + "\n"
    )
    return str(path)


def faulty_envs(tmp_path, faulty_fmu, num_envs=2, step_timeout=60.0, **parameters) -> ProcessVectorEnv:
    description = faulty_description(tmp_path, faulty_fmu, **parameters)
    thunks = [make_env("FMU-v0", {"description": description}) for _ in range(num_envs)]
    return ProcessVectorEnv(thunks, step_timeout=step_timeout)


def test_instances_of_a_slow_fmu_step_in_workers_those_of_a_fast_one_here(monkeypatch):
    """The pump with a 5 µs substep (a decision of two steps: about 6 ms here) goes to workers, the blow-out (20 µs a
    step) stays in this process, as does a single instance; $PUMPTURBINE_ENV_WORKERS overrides the choice."""
    monkeypatch.delenv("PUMPTURBINE_ENV_WORKERS", raising=False)
    slow = make_vector_env("PumpStartUp-v0", {"internal_step": 5e-6}, 2, 2)
    fast = make_vector_env("BlowOut-v0", {}, 1, 2)
    assert isinstance(slow, ProcessVectorEnv) and isinstance(fast, InProcessVectorEnv)
    assert isinstance(make_vector_env("PumpStartUp-v0", {"internal_step": 5e-6}, 2, 1), InProcessVectorEnv)
    monkeypatch.setenv("PUMPTURBINE_ENV_WORKERS", "1")
    forced = make_vector_env("BlowOut-v0", {}, 1, 2)
    assert isinstance(forced, ProcessVectorEnv)
    for vector_env in (slow, fast, forced):
        vector_env.close()


def test_workers_give_what_one_process_gives():
    """The same seeds and actions give the same observations, rewards, ends and infos, bit for bit, as the
    instances in this process, resets of finished instances included."""
    thunks = [make_env("BlowOutStochastic-v0", {}, 2) for _ in range(2)]
    in_process = gym.vector.SyncVectorEnv(thunks, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    in_workers = ProcessVectorEnv(thunks)
    results = []
    for vector_env in (in_process, in_workers):
        rng, steps = np.random.default_rng(0), []
        obs, _ = vector_env.reset(seed=3)
        steps.append(obs)
        for _ in range(70):  # past the first episodes' ends (60 decisions)
            obs, rewards, terminations, truncations, infos = vector_env.step(rng.integers(0, 2, size=2))
            steps += [obs, rewards, terminations, truncations, sorted(infos)]
            if "episode" in infos:
                steps += [infos["episode"]["r"], infos["_episode"]]
            if (terminations | truncations).any():
                obs, _ = vector_env.reset(options={"reset_mask": terminations | truncations})
                steps.append(obs)
        results.append(steps)
        vector_env.close()
    assert len(results[0]) == len(results[1]) > 350
    for ours, theirs in zip(*results):
        np.testing.assert_array_equal(ours, theirs)


def test_a_crashing_worker_ends_its_episode_and_is_replaced(tmp_path, faulty_fmu):
    envs_ = faulty_envs(tmp_path, faulty_fmu, crash_at=2)
    envs_.reset(seed=0)
    for _ in range(2):  # the second press of instance 0 crashes its worker; instance 1 never presses
        obs, rewards, terminations, truncations, infos = envs_.step(np.array([1, 0]))
    assert list(truncations) == [True, False] and not terminations.any()
    assert list(infos["_fmu_error"]) == [True, False]
    assert "the worker of environment 0" in infos["fmu_error"][0] and "died of SIGSEGV during step" in infos["fmu_error"][0]
    assert obs[0, 0] == pytest.approx(1 / 20)  # the last observation the lost worker gave: one press
    assert rewards[0] == 0.0 and envs_.replacements == 1
    assert infos["episode"]["r"][0] == pytest.approx(-0.1) and infos["episode"]["l"][0] == 1  # the step before

    obs, _ = envs_.reset(options={"reset_mask": truncations})
    assert obs[0, 0] == 0.0  # a fresh start in the fresh worker
    obs, rewards, terminations, truncations, _ = envs_.step(np.array([1, 1]))
    assert obs[:, 0] == pytest.approx([1 / 20, 1 / 20]) and not truncations.any()
    assert envs_.get_attr("episode")[0]["start"]["seed"] is not None  # seeded: the run stays reproducible
    envs_.close()


def test_a_worker_lost_in_a_reset_is_replaced_and_the_instance_starts_again(tmp_path, faulty_fmu):
    # crash_at_start drawn in [0, 1) at every reset: the initialization dies where it is 0.5 or more, as with seed 0 and
    # seed 1 of instances 0 and 1 here, and not with their fresh workers' first seeds
    envs_ = faulty_envs(tmp_path, faulty_fmu, crash_at_start="{uniform = [0, 1]}")
    obs, _ = envs_.reset(seed=0)
    assert envs_.replacements == 2 and list(obs[:, 0]) == [0.0, 0.0]
    seeds = [episode["start"]["seed"] for episode in envs_.get_attr("episode")]
    assert None not in seeds and not {0, 1} & set(seeds)  # each started on its fresh worker's own seed
    obs, _, _, truncations, _ = envs_.step(np.array([1, 1]))
    assert obs[:, 0] == pytest.approx([1 / 20, 1 / 20]) and not truncations.any()
    envs_.close()


def test_an_environment_whose_every_start_crashes_stops_with_one_message(tmp_path, faulty_fmu):
    envs_ = faulty_envs(tmp_path, faulty_fmu, num_envs=1, crash_at_start=1.0)
    with pytest.raises(WorkerLost, match=r"died of SIGSEGV during reset, in 3 resets in a row, each on a fresh worker: the environment cannot start"):  # fmt: skip
        envs_.reset(seed=0)
    assert envs_.replacements == 3
    envs_.close()


def test_a_hanging_worker_is_killed_after_the_timeout(tmp_path, faulty_fmu):
    envs_ = faulty_envs(tmp_path, faulty_fmu, step_timeout=1.0, hang_at=1)
    envs_.reset(seed=0)
    _, _, _, truncations, infos = envs_.step(np.array([0, 1]))
    assert list(truncations) == [False, True]
    assert (
        "the worker of environment 1" in infos["fmu_error"][1]
        and "answered nothing within 1 s of step" in infos["fmu_error"][1]
    )
    envs_.reset(options={"reset_mask": truncations})
    _, _, _, truncations, _ = envs_.step(np.array([0, 0]))
    assert not truncations.any()
    envs_.close()


def test_an_error_in_a_worker_is_raised_here(tmp_path, faulty_fmu):
    envs_ = faulty_envs(tmp_path, faulty_fmu)
    envs_.reset(seed=0)
    with pytest.raises(ValueError, match="not in the action space") as raised:
        envs_.step(np.array([0, 5]))
    assert "in the worker of environment 1" in "".join(raised.value.__notes__)
    obs, *_ = envs_.step(np.array([1, 1]))  # the workers answer the next step, not the last one's leftovers
    assert obs[:, 0] == pytest.approx([1 / 20, 1 / 20])
    envs_.close()


def test_a_crash_in_one_process_is_reported_at_the_next_start(tmp_path, faulty_fmu):
    """One instance in the training process: the crash kills the run, and the next start of a run beside it says it
    died in the FMU's step and which checkpoint to resume."""
    description = faulty_description(tmp_path, faulty_fmu, crash_at=3)
    program = textwrap.dedent(f"""\
        import os, sys
        import gymnasium as gym
        import envs
        run_dir = os.path.abspath(sys.argv[1])
        os.makedirs(run_dir)
        envs.record_crashes(run_dir)
        if sys.argv[2] == "crash":
            open(os.path.join(run_dir, "checkpoint.pt"), "w").close()
            env = gym.make("FMU-v0", description={description!r})
            env.reset(seed=0)
            for _ in range(3):
                env.step(1)
        """)
    crashed = subprocess.run([sys.executable, "-c", program, "runs/first", "crash"], cwd=tmp_path, capture_output=True, text=True)  # fmt: skip
    assert crashed.returncode == -11, crashed.stderr
    assert (tmp_path / "runs/first/crash.txt").read_text().startswith("Fatal Python error: Segmentation fault")
    again = subprocess.run([sys.executable, "-c", program, "runs/second", "fine"], cwd=tmp_path, capture_output=True, text=True)  # fmt: skip
    assert again.returncode == 0, again.stderr
    first = tmp_path / "runs" / "first"
    assert f"the run in {first} died of a segmentation fault in the FMU call do_step (fmi_instance.py:" in again.stdout
    assert f"its last checkpoint is {first}/checkpoint.pt: go on with the script that made it and --resume {first}/checkpoint.pt" in again.stdout  # fmt: skip
    assert not (tmp_path / "runs/second/crash.txt").exists()  # a run that ended well leaves no record
    third = subprocess.run([sys.executable, "-c", program, "runs/third", "fine"], cwd=tmp_path, capture_output=True, text=True)  # fmt: skip
    assert "died" not in third.stdout  # said once


def run_training(cwd: Path, *flags: str) -> subprocess.CompletedProcess:
    command = [sys.executable, str(ROOT / "algos" / "qrdqn.py"), *flags]
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "PUMPTURBINE_ENV_WORKERS": "1"}  # Faulty is fast
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, env=environment)


def test_training_goes_on_past_crashing_workers_and_repeats_itself(tmp_path, faulty_fmu):
    """qrdqn.py on Faulty with two instances in workers: the crashes end episodes, the run goes on to its end, and
    a second run (same seed) has the same episodes and losses, value for value. (No evaluations: those run in the
    training process, where a crash would end the run.)"""
    description = faulty_description(tmp_path, faulty_fmu, crash_at=12)
    flags = ["--env-id", "FMU-v0", "--env-kwargs", "description", description, "--num-envs", "2", "--seed", "4"]
    flags += ["--total-timesteps", "1200", "--learning-starts", "200", "--eval-interval", "0"]
    curves = []
    for name in ("first", "second"):
        (tmp_path / name).mkdir()
        result = run_training(tmp_path / name, *flags)
        assert result.returncode == 0, result.stderr[-3000:]
        assert "died of SIGSEGV during step; a fresh worker takes its place" in result.stdout
        (run_dir,) = (tmp_path / name / "runs").iterdir()
        events = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
        events.Reload()
        curves.append({tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in ("charts/episodic_return", "losses/loss", "charts/fmu_failures")})  # fmt: skip
    assert curves[0] == curves[1]
    assert curves[0]["charts/fmu_failures"][-1][1] >= 2 and len(curves[0]["charts/episodic_return"]) > 60


def test_a_run_with_instances_in_workers_resumes_bit_for_bit(tmp_path, monkeypatch):
    """Ctrl-C and --resume with two instances in workers: each worker's episode is replayed where it was, and the
    run ends with the same episodes and weights as the run left alone."""
    monkeypatch.setenv("PUMPTURBINE_ENV_WORKERS", "1")  # the blow-out is fast: in workers only when told
    check_interrupt_and_resume("qrdqn", load_script("algos/qrdqn.py"), tmp_path, "--num-envs", "2")
