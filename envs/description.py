"""Any co-simulation FMU as an environment, from a TOML or JSON description file.

``gym.make("FMU-v0", description="my_plant.toml")`` (or, from the algorithm scripts,
``--env-id FMU-v0 --env-kwargs description my_plant.toml``) builds a `DescribedFMUEnv`.
A description names the FMU, the step, what is observed, what the actions do, the
parameters to set at every reset, the reward and when an episode ends::

    fmu = "SimulinkModel.fmu"          # relative to this file
    step_size = 0.5                    # s, one doStep per environment step
    max_episode_steps = 20             # truncate after this many steps
    normalize_obs = true               # observations scaled to [0, 1] (default)

    [[observations]]                   # low/high default to the FMU's min/max
    name = "Measurement4.add"
    low = -10.0
    high = 10.0

    [actions]                          # one of: values (Discrete), choices (MultiDiscrete),
    inputs = ["Input4.signal1.In1"]    # or low + high (Box)
    values = [[0.0], [1.0]]            # one row of input values per discrete action

    [parameters]                       # a number, or {uniform = [low, high]} drawn at reset
    "Plant.gain" = 2.0

    [reward]                           # sum of weight * output after each step (SI units)
    "Measurement4.add" = -1.0

    [[terminate]]                      # terminated as soon as any condition holds
    variable = "Measurement4.add"
    above = 5.0                        # and/or below = ...

All values are in SI units, like the outputs the wrapper reads.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from envs.fmu_env import FMUEnv
from envs.specs import BoxActions, DiscreteActions, FMUEnvError, MultiDiscreteActions, Observation, Uniform, closest_matches

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_KEYS = {
    "fmu",
    "step_size",
    "max_episode_steps",
    "normalize_obs",
    "start_time",
    "observations",
    "actions",
    "parameters",
    "reward",
    "terminate",
}


def load_description(path: str | os.PathLike) -> dict[str, Any]:
    """Read a description file (``.toml`` or ``.json``) and check its keys."""
    path = Path(path)
    if not path.is_file():
        raise FMUEnvError(f"description file {str(path)!r} does not exist")
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as error:
        raise FMUEnvError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'}: {error}") from error
    for key in data:
        if key not in _KEYS:
            raise FMUEnvError(f"{path}: unknown key {key!r}{closest_matches(key, sorted(_KEYS))}")
    for key in ("fmu", "step_size", "observations", "actions"):
        if key not in data:
            raise FMUEnvError(f"{path}: the description needs {key!r}")
    data["fmu"] = str((path.parent / data["fmu"]).resolve())
    return data


def _observation(entry: Any, where: str) -> Observation:
    if isinstance(entry, str):
        return Observation(entry)
    if not isinstance(entry, Mapping) or "name" not in entry or set(entry) - {"name", "low", "high"}:
        raise FMUEnvError(f"{where}: each observation is a name or a table with name, low, high")
    return Observation(entry["name"], entry.get("low"), entry.get("high"))


def _actions(entry: Any, where: str):
    if not isinstance(entry, Mapping) or "inputs" not in entry:
        raise FMUEnvError(f"{where}: [actions] needs inputs and one of values, choices, low+high")
    kinds = [k for k in ("values", "choices", "low") if k in entry]
    if len(kinds) != 1:
        raise FMUEnvError(
            f"{where}: [actions] needs exactly one of values (Discrete), choices (MultiDiscrete) or low + high (Box)"
        )
    if kinds[0] == "values":
        return DiscreteActions(entry["inputs"], entry["values"])
    if kinds[0] == "choices":
        return MultiDiscreteActions(entry["inputs"], entry["choices"])
    if "high" not in entry:
        raise FMUEnvError(f"{where}: Box actions need both low and high")
    return BoxActions(entry["inputs"], entry["low"], entry["high"])


def _parameter(name: str, value: Any, where: str):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, Mapping) and set(value) == {"uniform"} and len(value["uniform"]) == 2:
        return Uniform(float(value["uniform"][0]), float(value["uniform"][1]))
    raise FMUEnvError(f"{where}: parameter {name!r} must be a number or {{uniform = [low, high]}}")


class DescribedFMUEnv(FMUEnv):
    """An `FMUEnv` whose task comes from a description file (see the module docstring).

    Reward: the weighted sum of the ``[reward]`` outputs after each step, each weighted
    output a term in ``info["reward_terms"]``. Terminated: when any ``[[terminate]]``
    condition holds (or the FMU asks to stop). Truncated: after ``max_episode_steps``.

    Args:
        description: path of the ``.toml`` or ``.json`` file.
        **overrides: top-level keys of the description to replace (e.g. ``fmu``,
            ``step_size``, ``normalize_obs``).
    """

    def __init__(self, description: str | os.PathLike, **overrides: Any):
        data = load_description(description)
        where = str(description)
        for key in overrides:
            if key not in _KEYS:
                raise FMUEnvError(f"unknown override {key!r}{closest_matches(key, sorted(_KEYS))}")
        data.update(overrides)
        parameters = {n: _parameter(n, v, where) for n, v in data.get("parameters", {}).items()}
        super().__init__(
            data["fmu"],
            observations=[_observation(o, where) for o in data["observations"]],
            actions=_actions(data["actions"], where),
            step_size=data["step_size"],
            parameters=parameters,
            normalize_obs=bool(data.get("normalize_obs", True)),
            max_episode_steps=data.get("max_episode_steps"),
            start_time=float(data.get("start_time", 0.0)),
        )
        self.reward_weights = {name: float(w) for name, w in data.get("reward", {}).items()}
        self.conditions = list(data.get("terminate", []))
        for name in self.reward_weights:
            self._output(name, f"{where}: reward")
        for condition in self.conditions:
            if (
                not isinstance(condition, Mapping)
                or "variable" not in condition
                or not ({"above", "below"} & set(condition))
                or set(condition) - {"variable", "above", "below"}
            ):
                raise FMUEnvError(f"{where}: each [[terminate]] needs variable and above and/or below")
            self._output(condition["variable"], f"{where}: terminate")
        self.reward_range = self._reward_bounds()

    def _output(self, name: str, role: str) -> None:
        if name not in self.output_names:
            self._variable(name, role)  # an unknown name gets the closest real ones
            raise FMUEnvError(f"{role} {name!r} is not an output of the FMU; outputs: {', '.join(self.output_names)}")

    def _reward_bounds(self) -> tuple[float, float] | None:
        """Per-step reward bounds from the outputs' ranges (as observed, else as declared),
        when all have them."""
        low = high = 0.0
        for name, weight in self.reward_weights.items():
            if name in self.observation_names:
                i = self.observation_names.index(name)
                a, b = self._obs_low[i], self._obs_high[i]
            else:
                try:
                    a, b = self._bounds(Observation(name))
                except FMUEnvError:
                    return None
            low += min(weight * a, weight * b)
            high += max(weight * a, weight * b)
        return (float(low), float(high))

    def step_reward(self, outputs, action):
        terms = {name: weight * outputs[name] for name, weight in self.reward_weights.items()}
        return sum(terms.values()), terms

    def is_terminated(self, outputs):
        for condition in self.conditions:
            value = outputs[condition["variable"]]
            if value > condition.get("above", math.inf) or value < condition.get("below", -math.inf):
                return True
        return False
