"""Where a recipe run's time goes: each script trained with ``recipes/pump_start_up.toml`` for ``--decisions``
decisions (``--total-timesteps``; the recipe's other flags as they are), its wall time split by clocks around the
calls that make it up, and the floor that its own work allows.

The clocks (one ``time.perf_counter`` pair a call; a call's time is its own, less the clocked calls inside it):

- ``fmu``: the FMU's calls (``envs/fmi_instance.py``: inputs, do_step, outputs, reset) for the training instances;
- ``environment``: the training environments' Python around them (``step_async``/``step_wait``/``reset``: the
  wrappers, the reward, the episode recorder, the vector env);
- ``acting``: the greedy network's forward pass for the training actions (``q_values``);
- ``acting loop``: the rest of the loop outside the update (ε, the actions, the done masks, array conversions);
- ``updates``: between ``step_async`` and ``step_wait``: the batches, forward and backward passes, optimizer steps,
  policy averaging, target copies (its logging aside);
- ``sampling``: drawing the batches from the replay buffer (part of an update);
- ``buffer``: adding the transitions (the n-step returns);
- ``logging``: TensorBoard's scalars and histograms, the episode bookkeeping, the progress lines;
- ``evaluation``: the greedy evaluations every ``eval_interval`` and at the end, their environment and FMU included;
- ``checkpoints``, ``demonstrations`` (the expert's 50 start-ups, once a run, their FMU included), ``setup``.

The floor of a full recipe run (200,000 decisions): its FMU steps × the measured FMU step + its updates × the
measured update (``updates`` + ``sampling`` over their count): what the run would cost with nothing else. The
minutes of a full run are extrapolated: setup and demonstrations once, the rest per decision.

    python scripts/benchmarks/profile_recipe_run.py                     # every script, 2 at a time
    python scripts/benchmarks/profile_recipe_run.py --algos qrdqn --jobs 1 --decisions 20000
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
from analysis_common import import_script, in_parallel  # noqa: E402

RECIPE = ROOT / "recipes" / "pump_start_up.toml"
FULL_DECISIONS = 200_000  # the recipe's total_timesteps
CATEGORIES = ["fmu", "environment", "acting", "acting loop", "updates", "sampling", "buffer", "logging", "evaluation", "checkpoints", "demonstrations", "setup"]  # fmt: skip
ONCE = {"setup", "demonstrations"}  # costs of a run, not of its decisions


@dataclass
class Args:
    algos: tuple[Literal["c51", "os_c51", "qrdqn", "iqn", "fqf"], ...] = ("qrdqn", "c51", "os_c51", "iqn", "fqf")
    """the scripts to profile"""
    decisions: int = 30_000
    """the decisions of each run (the recipe's 200,000 scaled down; its evaluations every 10,000 stay)"""
    seed: int = 1
    """the seed of each run"""
    jobs: int = 2
    """runs at a time (the pump benchmark trains two side by side)"""
    extra_flags: str = ""
    """flags added to every run, after the recipe's"""
    json_out: str | None = None
    """write the results there as JSON"""
    one: str | None = None
    """(internal) profile this script in this process and print its JSON"""


class Clock:
    """Exclusive time per category: entering a clocked call pauses the category it was called from."""

    def __init__(self):
        self.seconds, self.calls = defaultdict(float), defaultdict(int)
        self.stack = [["setup", time.perf_counter()]]

    def enter(self, category: str) -> None:
        now = time.perf_counter()
        self.seconds[self.stack[-1][0]] += now - self.stack[-1][1]
        self.stack.append([category, now])
        self.calls[category] += 1

    def leave(self) -> None:
        now = time.perf_counter()
        category, since = self.stack.pop()
        self.seconds[category] += now - since
        self.stack[-1][1] = now

    def set_phase(self, phase: str) -> None:
        """The loop's own time (the bottom of the stack) counts as `phase` from now on: "acting loop" or "updates"."""
        now = time.perf_counter()
        self.seconds[self.stack[-1][0]] += now - self.stack[-1][1]
        self.stack[-1] = [phase, now]

    def within(self, *categories: str) -> bool:
        return any(entry[0] in categories for entry in self.stack)

    def timed(self, function, category: str, skip_within=("evaluation", "demonstrations")):
        def clocked(*args, **kwargs):
            if self.within(*skip_within):
                return function(*args, **kwargs)
            self.enter(category)
            try:
                return function(*args, **kwargs)
            finally:
                self.leave()

        return clocked


def profile_one(algo: str, decisions: int, seed: int, extra_flags: str) -> dict:
    """One recipe run of algos/{algo}.py in this process, every clock around its calls; the seconds per category."""
    import shlex

    import torch
    from torch.utils.tensorboard import SummaryWriter

    from envs import fmi_instance

    module = import_script(ROOT / "algos" / f"{algo}.py", name=algo)
    clock = Clock()
    for cls in (fmi_instance.FMUInstance, fmi_instance.FMI2Instance, fmi_instance.FMI3Instance):
        for name in ("set_inputs", "read", "do_step", "reset", "initialize", "set_reals"):
            if name in vars(cls):
                setattr(cls, name, clock.timed(vars(cls)[name], "fmu"))
    for name in ("add_scalar", "add_histogram", "add_text"):
        setattr(SummaryWriter, name, clock.timed(getattr(SummaryWriter, name), "logging", skip_within=()))

    def timed_vector_env(*args, **kwargs):
        envs = make_vector_env(*args, **kwargs)
        for name in ("reset", "step_wait", "step_async", "call"):
            setattr(envs, name, clock.timed(getattr(envs, name), "environment"))
        step_async, step_wait = envs.step_async, envs.step_wait

        def updates_follow(actions):  # the update runs between sending the actions and collecting the steps
            step_async(actions)
            clock.set_phase("updates")

        def acting_follows():
            clock.set_phase("acting loop")
            return step_wait()

        envs.step_async, envs.step_wait = updates_follow, acting_follows
        return envs

    make_vector_env = module.make_vector_env
    module.make_vector_env = timed_vector_env
    for name, category in [
        ("add_demonstrations", "demonstrations"),
        ("evaluate_during_training", "evaluation"),
        ("log_start_distribution", "evaluation"),
        ("finish_run", "evaluation"),
        ("save_checkpoint", "checkpoints"),
        ("log_losses", "logging"),
        ("record_step", "logging"),
        ("print_progress", "logging"),
    ]:
        setattr(module, name, clock.timed(getattr(module, name), category))
    module.ReplayBuffer.add = clock.timed(module.ReplayBuffer.add, "buffer")
    module.ReplayBuffer.sample = clock.timed(module.ReplayBuffer.sample, "sampling")
    for value in vars(module).values():  # the network the actions come from
        if isinstance(value, type) and issubclass(value, torch.nn.Module) and "q_values" in vars(value):
            # only the loop's own call outside an update is acting: the update's calls are the update's
            skip = ("updates", "setup", "evaluation", "demonstrations")
            value.q_values = clock.timed(value.q_values, "acting", skip_within=skip)

    flags = ["--recipe", str(RECIPE), "--total-timesteps", str(decisions), "--seed", str(seed), *shlex.split(extra_flags)]
    args = module.parse_args(flags)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as directory:
        here = os.getcwd()
        os.chdir(directory)
        try:
            module.main(args)
        finally:
            os.chdir(here)
    wall = time.perf_counter() - start
    clock.enter("setup")  # closes the last slice
    seconds = {category: clock.seconds.get(category, 0.0) for category in CATEGORIES}
    updates = clock.calls["sampling"]
    return {
        "algo": algo,
        "decisions": decisions,
        "wall_s": wall,
        "seconds": seconds,
        "updates": updates,
        "action_repeat": args.action_repeat,
        "train_frequency": args.train_frequency,
        "learning_starts": args.learning_starts,
    }


def summary(result: dict) -> dict:
    """Per decision, per update and per FMU step, and a full recipe run's minutes and floor."""
    seconds, decisions = result["seconds"], result["decisions"]
    update_s = (seconds["updates"] + seconds["sampling"]) / max(result["updates"], 1)
    once = sum(seconds[c] for c in ONCE)
    besides_updates = (sum(seconds.values()) - once - seconds["updates"] - seconds["sampling"]) / decisions
    fmu_step_s = seconds["fmu"] / (decisions * result["action_repeat"])
    # the loop updates at the decisions past learning_starts that are multiples of train_frequency
    full_updates = (FULL_DECISIONS - 1) // result["train_frequency"] - result["learning_starts"] // result["train_frequency"]
    return {
        "per_decision_ms": (besides_updates + update_s * result["updates"] / decisions) * 1e3,
        "update_ms": update_s * 1e3,
        "fmu_step_us": fmu_step_s * 1e6,
        "full_run_min": (once + besides_updates * FULL_DECISIONS + update_s * full_updates) / 60,
        "floor_min": (FULL_DECISIONS * result["action_repeat"] * fmu_step_s + full_updates * update_s) / 60,
    }


def table(results: list[dict]) -> str:
    lines = [
        "| script | wall (s) | "
        + " | ".join(CATEGORIES)
        + " | per decision (ms) | update (ms) | FMU step (µs) | full run (min) | floor (min) |",  # fmt: skip
        "|---|---:|" + "---:|" * (len(CATEGORIES) + 5),
    ]
    for result in results:
        s, derived = result["seconds"], summary(result)
        shares = " | ".join(f"{s[c]:.1f} ({100 * s[c] / result['wall_s']:.0f} %)" for c in CATEGORIES)
        lines.append(
            f"| {result['algo']} | {result['wall_s']:.1f} | {shares} | {derived['per_decision_ms']:.2f} | "
            f"{derived['update_ms']:.2f} | {derived['fmu_step_us']:.1f} | {derived['full_run_min']:.1f} | {derived['floor_min']:.1f} |"
        )
    return "\n".join(lines)


def main(args: Args) -> list[dict]:
    if args.one:
        print(json.dumps(profile_one(args.one, args.decisions, args.seed, args.extra_flags)))
        return []
    if args.decisions < 2_000 or args.jobs < 1:
        raise SystemExit("error: --decisions must be >= 2000 (the recipe learns from 1,000 on) and --jobs >= 1")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}

    def run(algo: str) -> dict:
        command = [sys.executable, __file__, "--one", algo, "--decisions", str(args.decisions), "--seed", str(args.seed)]
        done = subprocess.run([*command, f"--extra-flags={args.extra_flags}"], capture_output=True, text=True, env=env)
        if done.returncode != 0:
            raise SystemExit(f"error: the run of {algo} failed:\n{done.stderr[-3000:]}")
        print(f"{algo}: done", flush=True)
        return json.loads(done.stdout.strip().splitlines()[-1])

    results = list(in_parallel(run, args.algos, args.jobs))
    for result in results:
        result.update(summary(result))
    print(f"{args.decisions} decisions of the recipe, seed {args.seed}, {args.jobs} at a time; seconds (share of the wall)")
    print(table(results))
    if args.json_out:
        Path(args.json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json_out).write_text(json.dumps({"args": vars(args), "results": results}, indent=1) + "\n")
    return results


if __name__ == "__main__":
    main(tyro.cli(Args))
