"""What the analysis scripts share: matplotlib, saved models of any of the five algorithm
scripts, environments, return distributions, the 1-Wasserstein distance and CSV files.

Not a script itself; the analysis scripts and the benchmark harnesses import it, the harnesses
for `run_logged` and `in_parallel`, the one way they run training jobs.
"""

from __future__ import annotations

import csv
import functools
import importlib.util
import json
import os
import pickle
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np
import scipy.stats
import torch
import tyro

from envs import ActionRepeat  # importing envs registers the project's environments
from envs.fmu_env import FMUEnv
from envs.specs import closest_matches

REPO = Path(__file__).resolve().parents[1]
ALGOS_DIR = REPO / "algos"

#: how the figures name the five scripts' ``exp_name``s
ALGORITHM_LABELS = {"c51": "C51", "os_c51": "OS-C51", "qrdqn": "QR-DQN", "iqn": "IQN", "fqf": "FQF"}


def run_cli(main, args_type: type, description: str) -> None:
    """A script's command line: its ``Args`` from tyro, then ``main`` on one torch thread. The
    networks are small and evaluated an observation at a time, where more threads only wait for
    each other (on a busy two-core machine a forward pass took 12 ms with two, 0.1 ms with one)."""
    args = tyro.cli(args_type, description=description)
    torch.set_num_threads(1)
    main(args)


def run_logged(command: Sequence[str], cwd: Path, log_path: Path, env: Mapping[str, str] | None = None) -> tuple[int, float]:
    """Run one job (a training run of an algos/ script) in `cwd`, the command line and then its output in
    `log_path`; its exit status and seconds. By default on one OpenMP thread, which keeps runs side by side at full
    speed (benchmarks/speed/README.md, "Runs side by side"); `env` replaces the environment."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"} if env is None else dict(env)
    start = time.time()
    with open(log_path, "w") as log:
        log.write("$ " + shlex.join(command) + "\n")
        log.flush()
        code = subprocess.run(list(command), cwd=cwd, stdout=log, stderr=subprocess.STDOUT, env=env).returncode
    return code, time.time() - start


def run_script(script: str, *flags: str, env: Mapping[str, str] | None = None) -> str:
    """Run another tool of scripts/ (``evaluate_policy.py``, ``best_schedule.py``...) with `flags` as its command
    line, as a user would; what it printed. A failure stops with the command and the tool's own error."""
    command = [sys.executable, str(REPO / "scripts" / script), *flags]
    result = subprocess.run(command, capture_output=True, text=True, env=env)
    if result.returncode != 0:
        raise SystemExit(f"error: {shlex.join(command)} failed:\n{result.stderr.strip()}")
    return result.stdout


def run_script_json(script: str, json_flag: str, *flags: str, env: Mapping[str, str] | None = None) -> tuple[str, dict]:
    """`run_script` of a tool that writes its results to the JSON file of `json_flag` (``--json``, ``--json-out``):
    what it printed, and the JSON it wrote (to a temporary file)."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "result.json"
        printed = run_script(script, *flags, json_flag, str(path), env=env)
        return printed, json.loads(path.read_text())


def open_intervals(schedule: Sequence[int]) -> list[tuple[int, int]]:
    """The [start, end) steps in which a 0/1 valve schedule is open."""
    out, start = [], None
    for t, a in enumerate([*schedule, 0]):
        if a and start is None:
            start = t
        elif not a and start is not None:
            out.append((start, t))
            start = None
    return out


def in_parallel(function: Callable, items: Iterable, jobs: int) -> Iterator:
    """function(item) for every item, `jobs` at a time (threads, each waiting on its own job), yielded in the order
    of the items as each is ready, so that a caller keeps every finished result whatever happens to the next."""
    with ThreadPoolExecutor(jobs) as pool:
        yield from pool.map(function, items)


def label(exp_name: str) -> str:
    return ALGORITHM_LABELS.get(exp_name, exp_name)


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend, or a message saying how to get it."""
    try:
        import matplotlib
    except ImportError:
        raise SystemExit(
            'error: the plots need matplotlib, an optional extra of this project: pip install -e ".[analysis]"'
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ---------------------------------------------------------------------------- saved models


@functools.lru_cache(maxsize=None)
def import_script(path: str | Path, name: str | None = None):
    """Import a script as a module without running it (its ``main`` stays idle), registered as
    ``name``: by default one that no other import of the script uses."""
    file = Path(path)
    name = name or f"_analysis_algo_{file.stem}"
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while being defined
    spec.loader.exec_module(module)
    return module


def load_saved_model(model_path: str | Path, algo_script: str | Path | None = None):
    """``(model, saved_dict)`` of a file that an algorithm script's ``--save-model`` wrote,
    rebuilt by that script's ``load_model`` on the CPU.

    The script is ``algos/{exp_name}.py`` by the ``exp_name`` saved with the model, or
    ``algo_script`` (for a copied or renamed script, or a run with its own ``--exp-name``).
    """
    path = Path(model_path)
    if not path.is_file():
        raise SystemExit(f"error: model file {str(path)!r} does not exist")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError) as error:
        raise SystemExit(
            f"error: {str(path)!r} is not a model saved by one of the algos/ scripts "
            f"(--save-model): torch cannot read it ({error})"
        ) from None
    if (
        not isinstance(saved, dict)
        or not isinstance(saved.get("args"), dict)
        or not {"exp_name", "env_id", "gamma"} <= set(saved["args"])
        or "model_state_dict" not in saved
    ):
        raise SystemExit(
            f"error: {str(path)!r} is not a model saved by one of the algos/ scripts "
            "(--save-model): it lacks their 'args' (exp_name, env_id, gamma) and weights"
        )
    exp_name = saved["args"]["exp_name"]
    script = Path(algo_script) if algo_script else ALGOS_DIR / f"{exp_name}.py"
    if not script.is_file():
        known = ", ".join(sorted(p.stem for p in ALGOS_DIR.glob("*.py")))
        raise SystemExit(
            f"error: the model was saved with exp_name {exp_name!r}, but there is no script "
            f"{str(script)!r}; name the script that trained it with --algo-script "
            f"(the project's: {known})"
        )
    module = import_script(str(script.resolve()))
    if not hasattr(module, "load_model"):
        raise SystemExit(f"error: {str(script)!r} has no load_model(path, device); is it one of the algos/ scripts?")
    if "n_step_cut" not in saved["args"]:
        raise SystemExit(
            f"error: {str(path)!r} was saved before the scripts' flags were renamed (it has no n_step_cut); "
            f"convert it with: python scripts/migrate_models.py {path}"
        )
    try:
        model, saved = module.load_model(str(path), device="cpu")
    except (KeyError, RuntimeError) as error:
        raise SystemExit(
            f"error: {str(path)!r} does not fit {str(script)!r} ({type(error).__name__}: {error}); "
            "name the script that trained it with --algo-script"
        ) from None
    return model, saved


def make_env(env_id: str, saved: dict, **overrides) -> gym.Env:
    """``gym.make(env_id)`` with the ``--env-kwargs`` the model was trained with (and ``overrides``
    of them), holding each action for the model's ``--action-repeat`` steps, or a message
    naming the closest registered ids."""
    if env_id not in gym.registry:
        raise SystemExit(f"error: unknown environment id {env_id!r}{closest_matches(env_id, list(gym.registry))}")
    env_kwargs = {**saved["args"].get("env_kwargs", {}), **overrides}
    try:
        env = gym.make(env_id, **env_kwargs)
    except TypeError as error:
        raise SystemExit(f"error: cannot make {env_id} with the model's --env-kwargs {env_kwargs}: {error}") from None
    action_repeat = saved["args"].get("action_repeat", 1)
    return ActionRepeat(env, action_repeat) if action_repeat > 1 else env


def check_fits(env: gym.Env, saved: dict, env_id: str) -> None:
    """The model's network must take this environment's observations and give its actions."""
    shape, n = env.observation_space.shape, getattr(env.action_space, "n", None)
    if shape != (saved["obs_dim"],) or n != saved["n_actions"]:
        raise SystemExit(
            f"error: the model takes {saved['obs_dim']} observations and gives {saved['n_actions']} "
            f"actions, but {env_id} has observation space {env.observation_space} and action "
            f"space {env.action_space}; it was trained on {saved['args']['env_id']}"
        )


def fmu_env(env: gym.Env, env_id: str) -> FMUEnv:
    """The `FMUEnv` under the wrappers, or a message that the analysis needs one."""
    inner = env.unwrapped
    if not isinstance(inner, FMUEnv):
        raise SystemExit(f"error: {env_id} is not an FMU environment; this analysis sets FMU parameters at reset")
    return inner


def fmu_parameter_default(env: FMUEnv, name: str) -> float:
    """The start value that the FMU's model description gives a parameter."""
    variables = {v.name: v for v in env.model_description.modelVariables}
    if name not in variables:
        raise SystemExit(
            f"error: model {env.model_description.modelName!r} has no parameter {name!r}"
            f"{closest_matches(name, list(variables))}"
        )
    return float(variables[name].start)


def start_observation(env: gym.Env, parameters: Mapping[str, float]) -> np.ndarray:
    """The observation at reset with these FMU parameters set for the episode."""
    obs, _ = env.reset(options={"parameters": dict(parameters)})
    return np.asarray(obs, dtype=np.float32)


# ---------------------------------------------------------------------------- distributions


def greedy_actions(model, obs: np.ndarray) -> np.ndarray:
    """The greedy actions (argmax of ``model.q_values``) of a batch of observations."""
    with torch.no_grad():
        return model.q_values(torch.as_tensor(obs, dtype=torch.float32)).argmax(1).numpy()


def return_distributions(model, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The learnt return distributions of a batch of observations, ``(values, weights)``,
    both ``[batch, n_actions, n_atoms]``: C51/OS-C51 atoms and their probabilities,
    QR-DQN/IQN quantiles with equal weights, FQF quantiles with their fraction widths."""
    with torch.no_grad():
        values, weights = model.return_distribution(torch.as_tensor(obs, dtype=torch.float32))
    return values.double().numpy(), weights.double().numpy()


def wasserstein_1(
    values_u: Sequence[float], weights_u: Sequence[float] | None, values_v: Sequence[float], weights_v: Sequence[float] | None
) -> float:
    """W1 between two discrete distributions (``None`` weights: all equal)."""
    return float(scipy.stats.wasserstein_distance(values_u, values_v, weights_u, weights_v))


def mean_and_variance(values: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance along the last axis of distributions given as values and weights."""
    weights = weights / weights.sum(-1, keepdims=True)
    mean = (weights * values).sum(-1)
    return mean, (weights * (values - mean[..., None]) ** 2).sum(-1)


def weighted_quantiles(values: np.ndarray, weights: np.ndarray, levels: list[float]) -> list[float]:
    """The quantiles of the distribution sum_k w_k delta_{v_k}: the smallest v whose cumulative weight reaches the level."""
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order]) / weights.sum()
    return [float(values[order][min(np.searchsorted(cumulative, level - 1e-12), len(values) - 1)]) for level in levels]


def discounted_return(rewards: Sequence[float], gamma: float) -> float:
    return float(np.sum(np.asarray(rewards, dtype=float) * gamma ** np.arange(len(rewards))))


# ---------------------------------------------------------------------------- output


def out_dir(requested: str | None, model_path: str | Path) -> Path:
    """``requested``, or by default the folder the model lies in (its run's folder)."""
    path = Path(requested) if requested else Path(model_path).resolve().parent
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[Sequence]) -> Path:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        writer.writerows(rows)
    return path
