"""Training speed: environment steps per second of the algorithm scripts, and of SB3-contrib's QRDQN.

1. ``algos/qrdqn.py`` against SB3-contrib's ``QRDQN`` with the same hyperparameters (the
   thesis's Table 7.1: 100 quantiles, batch 1024, a gradient step every 8 steps, ...), the
   same 64 x 64 network and the same environment, on CPU with one thread each. SB3-contrib
   runs in a virtual environment of its own that this script builds under ``.bench/sb3`` on
   first use (``scripts/sb3_qrdqn_driver.py``), with the same torch and this project installed.
2. Each of the five scripts with its Table 7.1 settings on ``BlowOut-v0``.

Every run trains from ``--learning-starts`` on (Table 7.1's later starts would leave a short
run without a single update), so the rates are those of training, not of collection alone.
The scripts' rate is their own ``charts/SPS`` at the end of the run; SB3's is the steps of
``model.learn`` over its time.

    python scripts/benchmark_training.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from benchmark_env import bench_python
from reproduce_thesis import THESIS_TIMESTEPS, as_flags, settings

ROOT = Path(__file__).resolve().parents[1]
ALGOS = ["c51", "os_c51", "qrdqn", "iqn", "fqf"]


@dataclass
class Args:
    total_timesteps: int = 10_000
    """environment steps of every timed run"""
    learning_starts: int = 1_024
    """the step training starts at, in every run (one batch of Table 7.1's 1024)"""
    sb3_env_ids: list[str] = field(default_factory=lambda: ["CartPole-v1", "BlowOut-v0"])
    """environments of the qrdqn.py against SB3-contrib comparison (empty: skip it)"""
    algos: list[str] = field(default_factory=lambda: list(ALGOS))
    """scripts to time with their Table 7.1 settings on BlowOut-v0"""
    seed: int = 1
    """seed of every run"""


def one_thread() -> dict:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def script_sps(algo: str, env_id: str, args: Args) -> float:
    """The final charts/SPS of one run of algos/{algo}.py with its Table 7.1 settings (training from --learning-starts)."""
    flags = {**settings(algo, THESIS_TIMESTEPS, fqf_table_settings=True), "learning-starts": args.learning_starts}
    with tempfile.TemporaryDirectory() as directory:
        command = [
            sys.executable,
            str(ROOT / "algos" / f"{algo}.py"),
            "--env-id",
            env_id,
            "--seed",
            str(args.seed),
            "--total-timesteps",
            str(args.total_timesteps),
            "--eval-interval",
            "0",
            "--distribution-log-interval",
            str(args.total_timesteps),
            *as_flags(flags),
        ]
        result = subprocess.run(command, cwd=directory, env=one_thread(), capture_output=True, text=True)
        if result.returncode != 0:
            raise SystemExit(f"error: {' '.join(command)} failed:\n{result.stderr[-2000:]}")
        (run,) = Path(directory, "runs").iterdir()
        events = EventAccumulator(str(run))
        events.Reload()
        return events.Scalars("charts/SPS")[-1].value


def sb3_python() -> Path:
    """SB3-contrib with the same torch and this project, in .bench/sb3."""
    return bench_python(
        "sb3",
        [["torch==2.13.0"], ["sb3-contrib==2.7.0", "-e", str(ROOT)]],
        "sb3-contrib 2.7.0 beside torch 2.13.0 and this project",
    )


def sb3_sps(env_id: str, args: Args) -> float:
    command = [
        str(sb3_python()),
        str(ROOT / "scripts" / "sb3_qrdqn_driver.py"),
        "--env-id",
        env_id,
        "--total-timesteps",
        str(args.total_timesteps),
        "--learning-starts",
        str(args.learning_starts),
        "--seed",
        str(args.seed),
    ]
    result = subprocess.run(command, env=one_thread(), capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"error: {' '.join(command)} failed:\n{result.stderr[-2000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])["sps"]


def main(args: Args) -> None:
    unknown = sorted(set(args.algos) - set(ALGOS))
    if unknown:
        raise SystemExit(f"error: unknown --algos {unknown}; the scripts are {ALGOS}")
    if not 0 < args.learning_starts < args.total_timesteps:
        raise SystemExit("error: --learning-starts must lie between 0 and --total-timesteps")
    print(f"{args.total_timesteps} steps per run, training from step {args.learning_starts}, CPU, one thread")
    if args.sb3_env_ids:
        print("\nqrdqn.py against SB3-contrib QRDQN (Table 7.1 settings, 64 x 64 network)")
        print(f"{'environment':<16}{'qrdqn.py SPS':>14}{'SB3 SPS':>10}{'ratio':>8}")
        for env_id in args.sb3_env_ids:
            ours, theirs = script_sps("qrdqn", env_id, args), sb3_sps(env_id, args)
            print(f"{env_id:<16}{ours:14.0f}{theirs:10.0f}{ours / theirs:8.2f}", flush=True)
    if args.algos:
        print("\nthe scripts with Table 7.1 settings on BlowOut-v0")
        print(f"{'script':<12}{'SPS':>8}")
        for algo in args.algos:
            print(f"{algo + '.py':<12}{script_sps(algo, 'BlowOut-v0', args):8.0f}", flush=True)


if __name__ == "__main__":
    main(tyro.cli(Args, description=__doc__))
