"""Simulation speed: the wrapper against bare loops and against fmugym, on the same FMU.

For each environment it times, on one core, the median cost of a step and of a reset:

- ``env.step``: the Gymnasium environment as ``gym.make`` returns it, and unwrapped
- ``fmpy loop``: fmpy's high-level ``setReal`` / ``doStep`` / ``getReal`` calls
- ``ctypes loop``: the same three FMI calls on preallocated ctypes buffers, the floor
  for any Python wrapper
- ``fmugym``: fmugym 0.2.0 (a published FMU-to-Gym wrapper) driving the blow-out FMU with
  the same observations and reward (``scripts/drivers/fmugym_driver.py``), in a virtual
  environment of its own that this script builds under ``.bench/fmugym`` on first use,
  because fmugym pins Gymnasium 0.29

The bare loops write the same inputs and read all the FMU's outputs, as the wrapper
does, so the differences are the wrappers' own costs (the model's integration is in all
of them). Then it measures throughput with 1, 2 and 4 environment instances, each in a
process of its own stepping random actions.

    python scripts/benchmarks/benchmark_env.py
"""

from __future__ import annotations

import ctypes
import json
import multiprocessing
import statistics
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import tyro
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

import envs  # noqa: F401
from benchmark_common import bench_python

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Args:
    env_ids: list[str] = field(default_factory=lambda: ["BlowOut-v0", "PumpStartUp-v0"])
    """environments to measure (their FMUs are measured in the bare loops)"""
    episodes: int = 200
    """timed episodes per variant (the median over episodes is reported)"""
    fmugym: bool = True
    """also time fmugym on the blow-out FMU (builds .bench/fmugym on first use)"""
    processes: list[int] = field(default_factory=lambda: [1, 2, 4])
    """instance counts for the throughput test, one process per instance"""
    throughput_seconds: float = 5.0
    """how long each throughput test steps"""
    seed: int = 0
    """seed of the random actions"""


def random_plans(env: gym.Env, episodes: int, length: int, seed: int) -> list[list]:
    env.action_space.seed(seed)
    return [[env.action_space.sample() for _ in range(length)] for _ in range(episodes)]


def time_env(env: gym.Env, plans: list[list]) -> tuple[float, float]:
    """Median µs per step and per reset over the episodes of ``plans``."""
    step_us, reset_us = [], []
    for plan in plans:
        t0 = time.perf_counter()
        env.reset()
        t1 = time.perf_counter()
        for a in plan:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                break
        t2 = time.perf_counter()
        reset_us.append((t1 - t0) * 1e6)
        step_us.append((t2 - t1) * 1e6 / len(plan))
    return statistics.median(step_us), statistics.median(reset_us)


class BareFMU:
    """The FMU of an FMUEnv driven without the wrapper, on its own extracted copy."""

    def __init__(self, env: envs.FMUEnv, directory: str):
        md = read_model_description(env.fmu_path)
        extract(env.fmu_path, unzipdir=directory)
        self.fmu = FMU2Slave(
            guid=md.guid, unzipDirectory=directory, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bare"
        )
        self.fmu.instantiate()
        by_name = {v.name: v.valueReference for v in md.modelVariables}
        self.inputs = [by_name[n] for n in env.action_spec.inputs]
        self.outputs = [by_name[n] for n in env.output_names]
        self.encode = env.action_values  # action -> input values, as the wrapper writes them
        self.h = env.step_size

    def start(self):
        self.fmu.reset()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def time_fmpy(self, plans):
        step_us, reset_us = [], []
        for plan in plans:
            inputs = [list(self.encode(a)) for a in plan]
            t0 = time.perf_counter()
            self.start()
            t1 = time.perf_counter()
            t = 0.0
            for values in inputs:
                self.fmu.setReal(self.inputs, values)
                self.fmu.doStep(t, self.h)
                self.fmu.getReal(self.outputs)
                t += self.h
            t2 = time.perf_counter()
            reset_us.append((t1 - t0) * 1e6)
            step_us.append((t2 - t1) * 1e6 / len(plan))
        return statistics.median(step_us), statistics.median(reset_us)

    def time_ctypes(self, plans):
        dll, c = self.fmu.dll, ctypes.c_void_p(self.fmu.component)
        set_real, get_real, do_step = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
        do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        n_in, n_out = ctypes.c_size_t(len(self.inputs)), ctypes.c_size_t(len(self.outputs))
        in_vr = (ctypes.c_uint * len(self.inputs))(*self.inputs)
        out_vr = (ctypes.c_uint * len(self.outputs))(*self.outputs)
        out = (ctypes.c_double * len(self.outputs))()
        step_us = []
        for plan in plans:
            rows = [(ctypes.c_double * len(self.inputs))(*self.encode(a)) for a in plan]
            self.start()
            t = 0.0
            t1 = time.perf_counter()
            for row in rows:
                set_real(c, in_vr, n_in, row)
                do_step(c, t, self.h, 1)
                get_real(c, out_vr, n_out, out)
                t += self.h
            t2 = time.perf_counter()
            step_us.append((t2 - t1) * 1e6 / len(plan))
        return statistics.median(step_us), float("nan")


def fmugym_python() -> Path:
    return bench_python("fmugym", [["fmugym==0.2.0"]], "fmugym 0.2.0; it pins Gymnasium 0.29")


def time_fmugym(fmu_path: str, episodes: int, seed: int) -> tuple[float, float]:
    result = subprocess.run(
        [
            str(fmugym_python()),
            str(ROOT / "scripts" / "drivers" / "fmugym_driver.py"),
            fmu_path,
            "--episodes",
            str(episodes),
            "--seed",
            str(seed),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    numbers = json.loads(result.stdout.strip().splitlines()[-1])
    return numbers["step_us"], numbers["reset_us"]


def _count_steps(env_id: str, seconds: float, seed: int, start, counts, index) -> None:
    env = gym.make(env_id)
    env.action_space.seed(seed + index)
    env.reset(seed=seed + index)
    start.wait()
    steps, end = 0, time.perf_counter() + seconds
    while time.perf_counter() < end:
        for _ in range(100):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
        steps += 100
    counts[index] = steps
    env.close()


def throughput(env_id: str, processes: int, seconds: float, seed: int) -> float:
    """Total environment steps per second of ``processes`` instances, one per process."""
    context = multiprocessing.get_context("spawn")
    start = context.Barrier(processes + 1)
    counts = context.Array("q", processes)
    workers = [context.Process(target=_count_steps, args=(env_id, seconds, seed, start, counts, i)) for i in range(processes)]
    for w in workers:
        w.start()
    start.wait()
    for w in workers:
        w.join()
    return sum(counts) / seconds


def main(args: Args) -> None:
    print(
        f"median over {args.episodes} episodes of random actions; one core; "
        "x ctypes = cost relative to the preallocated ctypes loop"
    )
    for env_id in args.env_ids:
        env = gym.make(env_id)
        # the pump start-up ends at its max_time by itself (no TimeLimit): its own step count
        length = env.spec.max_episode_steps or env.unwrapped.episode_steps
        plans = random_plans(env, args.episodes, length, args.seed)
        warm = plans[: max(1, args.episodes // 10)]
        rows = []
        for name, target in (("env.step (gym.make)", env), ("env.step (unwrapped)", env.unwrapped)):
            time_env(target, warm)
            rows.append((name, *time_env(target, plans)))
        with tempfile.TemporaryDirectory() as directory:
            bare = BareFMU(env.unwrapped, directory)
            bare.time_fmpy(warm)
            rows.append(("fmpy loop", *bare.time_fmpy(plans)))
            bare.time_ctypes(warm)
            rows.append(("ctypes loop", *bare.time_ctypes(plans)))
            bare.fmu.freeInstance()
        if args.fmugym and env_id == "BlowOut-v0":
            rows.append(("fmugym 0.2.0", *time_fmugym(env.unwrapped.fmu_path, args.episodes, args.seed)))
        env.close()

        floor = next(step for name, step, _ in rows if name == "ctypes loop")
        print(f"\n{env_id} ({length} steps of {env.unwrapped.step_size} s per episode)")
        print(f"{'variant':<24}{'us/step':>10}{'x ctypes':>10}{'us/reset':>11}")
        for name, step, reset in rows:
            reset_text = "" if np.isnan(reset) else f"{reset:11.1f}"
            print(f"{name:<24}{step:10.2f}{step / floor:10.2f}{reset_text}")

        print(f"{'instances (processes)':<24}{'steps/s':>10}{'x one':>10}")
        single = None
        for n in args.processes:
            rate = throughput(env_id, n, args.throughput_seconds, args.seed)
            single = single or rate
            print(f"{n:<24}{rate:10.0f}{rate / single:10.2f}")


if __name__ == "__main__":
    main(tyro.cli(Args))
