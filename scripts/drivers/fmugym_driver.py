"""Time fmugym (a published FMU-to-Gymnasium wrapper) on the blow-out FMU.

Run by ``benchmark_env.py`` inside a virtual environment of its own, because fmugym pins
Gymnasium 0.29; it imports nothing from this project. The environment is the thesis's
blow-out task written the way fmugym's README asks: a subclass of ``FMUGym`` with the
same input, observations and reward as ``BlowOut-v0``. Prints one JSON line with the
median cost of a step and of a reset.

    <venv>/bin/python scripts/drivers/fmugym_driver.py BlowOut.fmu --episodes 50
"""

import argparse
import json
import statistics
import time

import numpy as np
from fmugym import FMUGym, FMUGymConfig, VarSpace

OBSERVED = {"water_level": (0.0, 0.5), "air_mass_total": (0.0, 0.25), "prev_air_valve_cmd": (0.0, 1.0)}


class BlowOutFMUGym(FMUGym):
    def __init__(self, config):
        super().__init__(config)
        self.previous_action = 0.0

    def _get_info(self):
        return {}

    def _noisy_init(self):
        return {}

    def _process_action(self, action):
        return np.asarray(action, dtype=float)

    def compute_reward(self, obs, info):
        level = float(obs[0])
        fraction = level / 0.5
        r_level = -1.0 if fraction < 0.28 else (1.0 if fraction <= 0.79 else -level)
        action = float(self.current_action[0])
        r_switch = -1.0 if action != self.previous_action else 0.0
        self.previous_action = action
        return r_level - 0.2 * action + 0.8 * r_switch

    def reset(self, seed=None, options=None):
        self.previous_action = 0.0
        return super().reset(seed=seed, options=options)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("fmu")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--steps", type=int, default=120)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    inputs = VarSpace("inputs")
    inputs.add_var_box("air_valve_cmd", 0.0, 1.0)
    outputs = VarSpace("outputs")
    for name, (low, high) in OBSERVED.items():
        outputs.add_var_box(name, low, high)
    config = FMUGymConfig(
        fmu_path=args.fmu,
        start_time=0.0,
        stop_time=float(args.steps) + 1.0,
        sim_step_size=1.0,
        action_step_size=1.0,
        inputs=inputs,
        outputs=outputs,
        input_noise=VarSpace("input_noise"),
        output_noise=VarSpace("output_noise"),
        random_vars=VarSpace("random_vars"),
        terminations=VarSpace("terminations"),
    )
    env = BlowOutFMUGym(config)
    rng = np.random.default_rng(args.seed)
    step_us, reset_us = [], []
    for episode in range(args.episodes + 5):  # five to warm up
        actions = [np.array([float(a)]) for a in rng.integers(0, 2, args.steps)]
        t0 = time.perf_counter()
        env.reset()
        t1 = time.perf_counter()
        for a in actions:
            env.step(a)
        t2 = time.perf_counter()
        if episode >= 5:
            reset_us.append((t1 - t0) * 1e6)
            step_us.append((t2 - t1) * 1e6 / args.steps)
    env.close()
    print(json.dumps({"step_us": statistics.median(step_us), "reset_us": statistics.median(reset_us)}))


if __name__ == "__main__":
    main()
