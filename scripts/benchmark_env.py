"""How much an environment step costs: the wrapper against bare loops on the same FMU.

For each FMU it times, on one core, the median cost of a step and of a reset:

- ``env.step``: the Gymnasium environment as ``gym.make`` returns it, and unwrapped
- ``fmpy loop``: fmpy's high-level ``setReal`` / ``doStep`` / ``getReal`` calls
- ``ctypes loop``: the same three FMI calls on preallocated ctypes buffers, the floor
  for any Python wrapper

The same inputs are written and the same outputs read in every loop, so the differences
are the wrappers' overheads (the model's own integration cost is in all of them).

    python scripts/benchmark_env.py
"""

from __future__ import annotations

import ctypes
import statistics
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import tyro
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

import envs  # noqa: F401


@dataclass
class Args:
    env_id: str = "BlowOut-v0"
    """environment to measure (its FMU is measured in the bare loops)"""
    episodes: int = 200
    """timed episodes per variant (the median over episodes is reported)"""
    seed: int = 0
    """seed of the random actions"""


def actions_for(env: gym.Env, episodes: int, length: int, seed: int) -> list[list]:
    env.action_space.seed(seed)
    return [[env.action_space.sample() for _ in range(length)] for _ in range(episodes)]


def time_env(env: gym.Env, plans: list[list]) -> tuple[float, float]:
    step_us, reset_us = [], []
    for plan in plans:
        t0 = time.perf_counter()
        env.reset()
        t1 = time.perf_counter()
        for a in plan:
            env.step(a)
        t2 = time.perf_counter()
        reset_us.append((t1 - t0) * 1e6)
        step_us.append((t2 - t1) * 1e6 / len(plan))
    return statistics.median(step_us), statistics.median(reset_us)


class BareFMU:
    """The FMU of an FMUEnv driven without the wrapper, on its own extracted copy."""

    def __init__(self, env: envs.FMUEnv, directory: str):
        self.md = read_model_description(env.fmu_path)
        extract(env.fmu_path, unzipdir=directory)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=directory,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="bare")
        self.fmu.instantiate()
        by_name = {v.name: v.valueReference for v in self.md.modelVariables}
        self.inputs = [by_name[n] for n in env.action_spec.inputs]
        self.outputs = [by_name[n] for n in env.output_names]
        self.table = env._action_table
        self.h = env.step_size
        self.parameters = {by_name[n]: v for n, v in env.parameters.items() if not callable(v)}

    def start(self):
        self.fmu.reset()
        self.fmu.setupExperiment(startTime=0.0)
        if self.parameters:
            self.fmu.setReal(list(self.parameters), list(self.parameters.values()))
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def time_fmpy(self, plans):
        step_us, reset_us = [], []
        for plan in plans:
            t0 = time.perf_counter()
            self.start()
            t1 = time.perf_counter()
            t = 0.0
            for a in plan:
                self.fmu.setReal(self.inputs, list(self.table[a]))
                self.fmu.doStep(t, self.h)
                self.fmu.getReal(self.outputs)
                t += self.h
            t2 = time.perf_counter()
            reset_us.append((t1 - t0) * 1e6)
            step_us.append((t2 - t1) * 1e6 / len(plan))
        return statistics.median(step_us), statistics.median(reset_us)

    def time_ctypes(self, plans):
        dll, c = self.fmu.dll, self.fmu.component
        set_real, get_real, do_step = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
        do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        n_in, n_out = len(self.inputs), len(self.outputs)
        in_vr = (ctypes.c_uint * n_in)(*self.inputs)
        out_vr = (ctypes.c_uint * n_out)(*self.outputs)
        out = (ctypes.c_double * n_out)()
        rows = [(ctypes.c_double * n_in)(*row) for row in self.table]
        step_us = []
        for plan in plans:
            self.start()
            t = 0.0
            t1 = time.perf_counter()
            for a in plan:
                set_real(c, in_vr, n_in, rows[a])
                do_step(c, t, self.h, 1)
                get_real(c, out_vr, n_out, out)
                t += self.h
            t2 = time.perf_counter()
            step_us.append((t2 - t1) * 1e6 / len(plan))
        return statistics.median(step_us), float("nan")


def main(args: Args) -> None:
    import tempfile

    env = gym.make(args.env_id)
    length = env.spec.max_episode_steps
    plans = actions_for(env, args.episodes, length, args.seed)
    warm = plans[: max(1, args.episodes // 10)]
    rows = []
    time_env(env, warm)
    rows.append(("env.step (gym.make)",) + time_env(env, plans))
    time_env(env.unwrapped, warm)
    rows.append(("env.step (unwrapped)",) + time_env(env.unwrapped, plans))
    with tempfile.TemporaryDirectory() as directory:
        bare = BareFMU(env.unwrapped, directory)
        bare.time_fmpy(warm)
        rows.append(("fmpy loop",) + bare.time_fmpy(plans))
        bare.time_ctypes(warm)
        rows.append(("ctypes loop",) + bare.time_ctypes(plans))
        bare.fmu.freeInstance()
    env.close()

    floor = rows[-1][1]
    print(f"{args.env_id}: median over {args.episodes} episodes of {length} random steps")
    print(f"{'variant':<24}{'us/step':>10}{'x ctypes':>10}{'us/reset':>10}")
    for name, step, reset in rows:
        reset_text = "" if np.isnan(reset) else f"{reset:10.1f}"
        print(f"{name:<24}{step:10.2f}{step / floor:10.2f}{reset_text}")


if __name__ == "__main__":
    main(tyro.cli(Args))
