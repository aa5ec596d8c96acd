"""A Gymnasium environment over any FMI 2.0 or 3.0 co-simulation FMU.

`FMUEnv` is told which FMU variables are actions, observations and parameters. Each
`step` writes the action to the FMU's inputs, advances the FMU by one communication step
(one ``doStep``) and reads the outputs back; each `reset` brings the FMU back to its start
(``fmi2Reset``/``fmi3Reset``, or a fresh instance when that fails) and sets the parameters,
which may be drawn anew from seeded distributions.

Every instance works on its own extracted copy of the FMU, because Simulink Compiler
exports keep global state: two instances loaded from one folder corrupt each other. The
copy is removed on `close()` or, failing that, when the environment is garbage collected.
The FMI calls go through `envs.fmi_instance` (one class per FMI version), the specs of
observations, actions and parameters are in `envs.specs`.

Failures never crash a training run: a Discard from ``doStep`` (or an FMI 3 terminate
request) ends the episode as ``terminated``; an Error ends it as ``truncated`` (the state
is not terminal, the simulation is just lost) with the FMU's message in
``info["fmu_error"]``, and the next `reset` starts a fresh instance.

Subclasses give the task: `step_reward` and `is_terminated` see the outputs of each
step by FMU variable name, in SI units.
"""

from __future__ import annotations

import logging
import math
import os
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from fmpy import fmi2
from fmpy.fmi1 import FMICallException
from fmpy.model_description import ScalarVariable

from envs.fmi_instance import STATUS_LEVELS, STATUS_NAMES, FMUInstance, open_instance
from envs.specs import (
    ActionSpec,
    BoxActions,
    DiscreteActions,
    FMUEnvError,
    MultiDiscreteActions,
    Observation,
    ParameterValue,
    Uniform,
    closest_matches,
    read_model_description,
)

logger = logging.getLogger(__name__)


def whole_steps(duration: float, step_size: float) -> int:
    """The number of steps of ``step_size`` seconds in ``duration`` seconds (an episode's length);
    a ValueError unless that is a positive whole number."""
    steps = round(duration / step_size) if duration > 0 and math.isfinite(duration) else 0
    if steps < 1 or abs(steps * step_size - duration) > 1e-9 * duration:
        raise ValueError(f"max_time {duration} s must be a positive whole number of steps of {step_size} s")
    return steps


@dataclass(eq=False)
class Snapshot:
    """A moment of an episode (`FMUEnv.save_state`): the FMU's own state and the
    environment's. Valid for the FMU instance that made it; its memory is freed when the
    snapshot is garbage-collected."""

    fmu_state: Any
    time: float
    elapsed_steps: int
    last_obs: np.ndarray
    task_state: Any
    instance: Any


def _float_or_none(value: Any) -> float | None:
    return None if value in (None, "") else float(value)


class FMUEnv(gym.Env):
    """A Gymnasium environment that steps an FMI co-simulation FMU.

    Args:
        fmu: path of the ``.fmu`` file (FMI 2.0 or 3.0, co-simulation).
        observations: variables read after every step, as names or `Observation`s with
            bounds (the FMU's min/max by default; in SI units).
        actions: how actions map onto the FMU's inputs (`DiscreteActions`,
            `MultiDiscreteActions` or `BoxActions`).
        step_size: communication step in seconds; one ``doStep`` per environment step.
            For an FMU with a fixed step it must be a whole multiple of that step.
        parameters: values set before initialization at every reset, by FMU variable
            name: a number, or a callable drawing from the environment's seeded
            generator (e.g. `Uniform`). ``reset(options={"parameters": {...}})``
            overrides them for one episode; the episode's values are in the reset's
            ``info["parameters"]``.
        disturbances: FMU inputs the agent does not drive, set before every step, by name:
            a number, or a callable drawing from the environment's seeded generator
            afresh at every step (noise that keeps the plant Markov, unlike parameters
            drawn once per episode and hidden). Each step's values are in
            ``info["disturbances"]``.
        normalize_obs: scale observations to [0, 1] by their bounds (else SI units);
            either way values outside the bounds are clipped into them.
        max_episode_steps: truncate after this many steps (None: never; registered
            environments use Gymnasium's ``TimeLimit`` instead).
        start_time: simulation time at reset.
        stop_time: end of the experiment, told to the FMU at initialization (None: not
            defined). An FMI 3 FMU may request to terminate there, which ends the
            episode as ``terminated`` with ``info["fmu_status"] == "terminate"``.
        debug_logging: ask the FMU for its debug messages (forwarded to ``logging``).
        observe_parameters: append the `Uniform` parameters drawn at each reset to every
            observation (scaled by their ranges like the outputs, in the order given), so
            that a plant drawn once per episode is no longer hidden from the agent.
    """

    metadata = {"render_modes": []}
    #: bounds of one step's reward, for algorithms that size a support of returns (Gymnasium 1 no longer
    #: declares it); subclasses that know their reward narrow it
    reward_range: tuple[float, float] = (-math.inf, math.inf)
    #: bounds of a whole episode's undiscounted return, where the environment can give tighter ones than
    #: reward_range times the horizon (None: not declared)
    return_range: tuple[float, float] | None = None

    def __init__(
        self,
        fmu: str | os.PathLike,
        observations: Sequence[str | Observation],
        actions: ActionSpec,
        step_size: float,
        parameters: Mapping[str, ParameterValue] | None = None,
        *,
        normalize_obs: bool = True,
        max_episode_steps: int | None = None,
        start_time: float = 0.0,
        stop_time: float | None = None,
        debug_logging: bool = False,
        disturbances: Mapping[str, ParameterValue] | None = None,
        observe_parameters: bool = False,
    ):
        self.fmu_path = str(Path(fmu))
        md = read_model_description(self.fmu_path)
        self.model_description = md
        if md.coSimulation is None:
            raise FMUEnvError(
                f"{self.fmu_path!r} supports only model exchange; FMUEnv drives co-simulation "
                "FMUs (export the model for co-simulation, e.g. Simulink Compiler's "
                "'Co-Simulation' FMU target)"
            )
        self._variables = {v.name: v for v in md.modelVariables}
        self.step_size = self._check_step_size(float(step_size))
        self.start_time = float(start_time)
        self.stop_time = None if stop_time is None else float(stop_time)
        if self.stop_time is not None and not self.start_time < self.stop_time < math.inf:
            raise FMUEnvError(f"stop_time {stop_time} must be finite and after start_time {self.start_time}")
        self.max_episode_steps = max_episode_steps
        self.normalize_obs = normalize_obs
        self.debug_logging = debug_logging
        self.parameters = dict(parameters or {})
        for name in self.parameters:
            self._settable(name, "parameter")

        # every output, plus observed variables that are not outputs, in one read
        self.output_names = [v.name for v in md.modelVariables if v.causality == "output"]
        obs_specs = [o if isinstance(o, Observation) else Observation(o) for o in observations]
        if not obs_specs:
            raise FMUEnvError("observations: name at least one FMU variable to observe")
        read_names = list(self.output_names)
        for o in obs_specs:
            self._variable(o.name, "observation")
            if o.name not in read_names:
                read_names.append(o.name)
        self._read_names = read_names
        self._obs_index = np.array([read_names.index(o.name) for o in obs_specs])
        self.observation_names = [o.name for o in obs_specs]
        low, high = zip(*(self._bounds(o) for o in obs_specs))
        self._obs_low, self._obs_high = np.array(low), np.array(high)
        self._obs_scale = 1.0 / (self._obs_high - self._obs_low)
        # the parameters drawn at each reset, appended to every observation when observed
        self.observed_parameters = (
            [n for n, v in self.parameters.items() if isinstance(v, Uniform)] if observe_parameters else []
        )
        if observe_parameters and not self.observed_parameters:
            raise FMUEnvError("observe_parameters: no parameter is drawn at reset (give Uniform parameters)")
        drawn = [self.parameters[n] for n in self.observed_parameters]
        self._parameter_low = np.array([u.low for u in drawn])
        self._parameter_high = np.array([u.high for u in drawn])
        self._parameter_obs = np.zeros(len(drawn), dtype=np.float32)
        if normalize_obs:
            shape = (len(obs_specs) + len(drawn),)
            self.observation_space = gym.spaces.Box(0.0, 1.0, shape, dtype=np.float32)
        else:
            self.observation_space = gym.spaces.Box(
                np.concatenate([self._obs_low, self._parameter_low]).astype(np.float32),
                np.concatenate([self._obs_high, self._parameter_high]).astype(np.float32),
                dtype=np.float32,
            )
        self._si_factor, self._si_offset = self._si_conversion(read_names)

        self.action_spec = actions
        self.action_space, self._action_table = self._action_space(actions)
        self.disturbances = dict(disturbances or {})
        self._n_action_inputs = len(actions.inputs)  # the disturbances follow them in the input buffer
        for name in self.disturbances:
            variable = self._variable(name, "disturbance")
            if variable.causality != "input" or name in actions.inputs:
                raise FMUEnvError(
                    f"disturbance {name!r} must be an FMU input that the actions do not drive "
                    f"(its causality is {variable.causality!r})"
                )

        self._instance: FMUInstance | None = None
        self._finalizer = None
        self._needs_fresh_instance = True
        self._last_message = ""
        self._last_obs: np.ndarray | None = None
        self._elapsed_steps = 0

    # ------------------------------------------------------------------ description checks

    def _variable(self, name: str, role: str) -> ScalarVariable:
        variable = self._variables.get(name)
        if variable is None:
            raise FMUEnvError(
                f"{role} {name!r}: model {self.model_description.modelName!r} has no such "
                f"variable{closest_matches(name, list(self._variables))}"
            )
        if variable.type not in ("Real", "Float64", "Float32"):
            raise FMUEnvError(f"{role} {name!r} is of type {variable.type}; only real (Real, Float64) variables are supported")
        return variable

    def _settable(self, name: str, role: str) -> ScalarVariable:
        variable = self._variable(name, role)
        if variable.causality in ("parameter", "input") or (
            variable.causality == "local" and variable.initial in ("exact", "approx") and variable.variability != "constant"
        ):
            return variable
        raise FMUEnvError(f"{role} {name!r} has causality {variable.causality!r} and cannot be set; parameters and inputs can")

    def _check_step_size(self, step_size: float) -> float:
        if not (step_size > 0 and math.isfinite(step_size)):
            raise FMUEnvError(f"step_size must be a positive number of seconds, got {step_size}")
        cs = self.model_description.coSimulation
        if cs.canHandleVariableCommunicationStepSize:
            return step_size
        experiment = self.model_description.defaultExperiment
        fixed = getattr(cs, "fixedInternalStepSize", None) or (experiment.stepSize if experiment is not None else None)
        if fixed:
            fixed = float(fixed)
            multiple = step_size / fixed
            if abs(multiple - round(multiple)) > 1e-9 * max(1.0, multiple) or round(multiple) < 1:
                raise FMUEnvError(
                    f"step_size {step_size} s is not a whole multiple of the FMU's fixed step "
                    f"{fixed} s; use e.g. {fixed}, {2 * fixed} or {4 * fixed}"
                )
        return step_size

    def _declared(self, variable: ScalarVariable, attribute: str) -> Any:
        value = getattr(variable, attribute, None)
        if value in (None, "") and variable.declaredType is not None:
            value = getattr(variable.declaredType, attribute, None)
        return value

    def _unit(self, variable: ScalarVariable):
        name = self._declared(variable, "unit")
        for unit in self.model_description.unitDefinitions:
            if unit.name == name:
                return unit
        return None

    def _bounds(self, o: Observation) -> tuple[float, float]:
        variable = self._variables[o.name]
        low = o.low if o.low is not None else _float_or_none(self._declared(variable, "min"))
        high = o.high if o.high is not None else _float_or_none(self._declared(variable, "max"))
        unit = self._unit(variable)
        if unit is not None and unit.baseUnit is not None:  # declared bounds are in FMU units
            if o.low is None and low is not None:
                low = low * unit.baseUnit.factor + unit.baseUnit.offset
            if o.high is None and high is not None:
                high = high * unit.baseUnit.factor + unit.baseUnit.offset
        if low is None or high is None or not math.isfinite(low) or not math.isfinite(high):
            raise FMUEnvError(
                f"observation {o.name!r}: the FMU declares no finite min/max; give bounds, "
                f"e.g. Observation({o.name!r}, low=..., high=...)"
            )
        if not low < high:
            raise FMUEnvError(f"observation {o.name!r}: low {low} must be below high {high}")
        return float(low), float(high)

    def _si_conversion(self, names: Sequence[str]):
        factor, offset = np.ones(len(names)), np.zeros(len(names))
        for i, name in enumerate(names):
            unit = self._unit(self._variables[name])
            if unit is not None and unit.baseUnit is not None:
                factor[i], offset[i] = unit.baseUnit.factor, unit.baseUnit.offset
        if np.all(factor == 1) and np.all(offset == 0):
            return None, None  # the common case: skip the conversion in the hot path
        return factor, offset

    def _action_space(self, spec: ActionSpec):
        inputs = list(spec.inputs)
        if not inputs:
            raise FMUEnvError("actions: name at least one FMU input")
        for name in inputs:
            variable = self._variable(name, "action input")
            if variable.causality != "input":
                raise FMUEnvError(f"action input {name!r} has causality {variable.causality!r}; actions must drive inputs")
        if isinstance(spec, DiscreteActions):
            table = np.asarray(spec.values, dtype=float)
            if table.ndim != 2 or table.shape[1] != len(inputs) or len(table) < 1:
                raise FMUEnvError(f"DiscreteActions: values must be rows of {len(inputs)} numbers")
            return gym.spaces.Discrete(len(table)), table
        if isinstance(spec, MultiDiscreteActions):
            if len(spec.choices) != len(inputs) or any(len(c) < 1 for c in spec.choices):
                raise FMUEnvError("MultiDiscreteActions: give one non-empty list of choices per input")
            table = [np.asarray(c, dtype=float) for c in spec.choices]
            return gym.spaces.MultiDiscrete([len(c) for c in table]), table
        if isinstance(spec, BoxActions):
            low, high = np.asarray(spec.low, float), np.asarray(spec.high, float)
            if low.shape != (len(inputs),) or high.shape != (len(inputs),) or np.any(low > high):
                raise FMUEnvError("BoxActions: low and high need one value per input, low <= high")
            return gym.spaces.Box(low.astype(np.float32), high.astype(np.float32)), None
        raise FMUEnvError(f"actions must be DiscreteActions, MultiDiscreteActions or BoxActions, got {type(spec).__name__}")

    # ------------------------------------------------------------------ the task (override)

    def step_reward(self, outputs: dict[str, float], action: Any) -> tuple[float, dict[str, float]]:
        """The reward of the step that produced ``outputs``, and its terms by name."""
        return 0.0, {}

    def is_terminated(self, outputs: dict[str, float]) -> bool:
        """Whether the state after this step is terminal."""
        return False

    # ------------------------------------------------------------------ FMU plumbing

    def _log(self, status: int, category: str, message: str) -> None:
        if status >= fmi2.fmi2Discard:
            self._last_message = message
        status = status if 0 <= status < len(STATUS_LEVELS) else 3
        logger.log(STATUS_LEVELS[status], "%s [%s] %s", self.model_description.modelName, category, message)

    def _new_instance(self) -> None:
        self._release_instance()
        md = self.model_description
        instance = open_instance(self.fmu_path, md, f"{md.modelName}-{id(self):x}", self.debug_logging, self._weak_log())
        self._instance = instance
        self._finalizer = weakref.finalize(self, instance.release)
        inputs = [*self.action_spec.inputs, *self.disturbances]
        instance.bind(
            [self._variables[n].valueReference for n in inputs], [self._variables[n].valueReference for n in self._read_names]
        )
        self._in_values, self._out_values = instance.inputs, instance.outputs

    def _weak_log(self):
        # the instance's callbacks must not keep the environment alive
        ref = weakref.ref(self)

        def log(status, category, message):
            env = ref()
            if env is not None:
                env._log(status, category, message)
            else:
                logger.log(STATUS_LEVELS[min(max(status, 0), 5)], "[%s] %s", category, message)

        return log

    def _outputs_si(self) -> np.ndarray:
        if self._si_factor is None:
            return self._out_values.copy()
        return self._out_values * self._si_factor + self._si_offset

    def _observe(self, values: np.ndarray) -> np.ndarray:
        x = values[self._obs_index]
        if self.normalize_obs:
            x -= self._obs_low
            x *= self._obs_scale
            # minimum/maximum: np.clip costs microseconds on arrays this small
            np.minimum(np.maximum(x, 0.0, out=x), 1.0, out=x)
        else:
            np.minimum(np.maximum(x, self._obs_low, out=x), self._obs_high, out=x)
        if self.observed_parameters:
            return np.concatenate([x.astype(np.float32), self._parameter_obs])
        return x.astype(np.float32)

    def _outputs_dict(self, values: np.ndarray) -> dict[str, float]:
        return dict(zip(self.output_names, values[: len(self.output_names)].tolist()))

    def _initialize(self, values: dict[str, float]) -> None:
        references = [self._variables[n].valueReference for n in values]
        self._instance.initialize(references, list(values.values()), self.start_time, self.stop_time)

    def _restart(self, values: dict[str, float]) -> None:
        """Bring the FMU to its start with ``values`` set: reset if possible, else anew."""
        if not self._needs_fresh_instance:
            try:
                self._instance.reset()
                self._initialize(values)
                return
            except FMICallException:
                logger.info("%s: reset failed (%s); instantiating anew", self.model_description.modelName, self._last_message)
        self._new_instance()
        self._initialize(values)

    def save_state(self) -> Snapshot:
        """Save the current moment of the episode, to branch from it with `restore_state`
        (for FMUs with ``canGetAndSetFMUstate``; searches and what-if rollouts use it)."""
        if self._last_obs is None:
            raise gym.error.ResetNeeded("call reset() before save_state()")
        if not self.model_description.coSimulation.canGetAndSetFMUstate:
            raise FMUEnvError(f"{self.model_description.modelName} cannot save its state (canGetAndSetFMUstate is false)")
        instance = self._instance
        snapshot = Snapshot(
            instance.save_state(), self._time, self._elapsed_steps, self._last_obs.copy(), self.task_state(), instance
        )
        weakref.finalize(snapshot, instance.free_state, snapshot.fmu_state)
        return snapshot

    def restore_state(self, snapshot: Snapshot) -> np.ndarray:
        """Go back to a saved moment; returns its observation."""
        if snapshot.instance is not self._instance or self._needs_fresh_instance:
            raise FMUEnvError(
                "this snapshot belongs to an FMU instance that is gone (a failure or close() replaced it); save a new one"
            )
        self._instance.restore_state(snapshot.fmu_state)
        self._time, self._elapsed_steps = snapshot.time, snapshot.elapsed_steps
        self._last_obs = snapshot.last_obs.copy()
        self.restore_task_state(snapshot.task_state)
        return self._last_obs.copy()

    def task_state(self) -> Any:
        """What a subclass keeps between steps (e.g. the previous action), for snapshots."""
        return None

    def restore_task_state(self, state: Any) -> None:
        """Restore what `task_state` returned."""

    def set_values(self, values: Mapping[str, float]) -> None:
        """Write inputs or tunable parameters now, between steps (e.g. a plant change)."""
        if self._last_obs is None:
            raise gym.error.ResetNeeded("call reset() before set_values()")
        names = list(values)
        vrs = [self._settable(n, "value").valueReference for n in names]
        numbers = [float(values[n]) for n in names]
        not_finite = {n: x for n, x in zip(names, numbers) if not math.isfinite(x)}
        if not_finite:
            raise FMUEnvError(f"values must be finite numbers, not {not_finite}")
        try:
            self._instance.set_reals(vrs, numbers)
        except FMICallException as error:
            raise FMUEnvError(f"setting {names} failed: {self._last_message or error}") from error

    @property
    def time(self) -> float:
        """The simulation time the FMU has reached, s."""
        return self._time

    # ------------------------------------------------------------------ Gymnasium API

    def _draw(self, values: Mapping[str, ParameterValue]) -> dict[str, float]:
        """Numbers as they are, distributions drawn from the environment's seeded generator."""
        return {name: float(v(self.np_random) if callable(v) else v) for name, v in values.items()}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        values = self._draw(self.parameters)
        overrides = (options or {}).get("parameters", {})
        for name, v in overrides.items():
            self._settable(name, "parameter")
            values[name] = float(v)
        not_finite = {name: v for name, v in values.items() if not math.isfinite(v)}
        if not_finite:
            raise FMUEnvError(f"parameters must be finite numbers, not {not_finite}")
        if self.observed_parameters:
            # clipped to the observation space, like the outputs (an override may lie outside the range)
            drawn = np.clip([values[n] for n in self.observed_parameters], self._parameter_low, self._parameter_high)
            if self.normalize_obs:
                span = self._parameter_high - self._parameter_low
                drawn = np.divide(drawn - self._parameter_low, span, out=np.zeros_like(drawn), where=span > 0)
            self._parameter_obs = drawn.astype(np.float32)
        self._last_message = ""
        try:
            self._restart(values)
        except FMICallException as error:
            self._needs_fresh_instance = True
            raise FMUEnvError(
                f"{self.model_description.modelName}: initialization failed ({error}): "
                f"{self._last_message or 'the FMU gave no message'}; parameters {values}"
            ) from error
        self._needs_fresh_instance = False
        self._time = self.start_time
        self._elapsed_steps = 0
        if self._instance.read() > fmi2.fmi2Warning:
            self._needs_fresh_instance = True
            raise FMUEnvError(f"{self.model_description.modelName}: reading the outputs failed: {self._last_message}")
        outputs = self._outputs_si()
        self._last_obs = self._observe(outputs)
        return self._last_obs, {"outputs": self._outputs_dict(outputs), "parameters": values}

    def action_values(self, action) -> np.ndarray:
        """The values an action writes to the FMU's inputs, in the order of ``inputs``."""
        spec = self.action_spec
        if isinstance(spec, DiscreteActions) and isinstance(action, (int, np.integer)):  # every step: the short way
            if not 0 <= action < len(self._action_table):  # numpy would wrap -1 to the last row
                raise ValueError(self._not_an_action(action))
            return self._action_table[action]
        try:
            if isinstance(action, (str, bytes)):  # numpy would read "1" as 1.0
                raise TypeError
            values = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(self._not_an_action(action, "not a number")) from None
        if not np.all(np.isfinite(values)):
            raise ValueError(self._not_an_action(action, "not a finite number"))
        if isinstance(spec, (DiscreteActions, MultiDiscreteActions)) and not np.all(values == np.round(values)):
            raise ValueError(self._not_an_action(action, "not a whole number"))
        if isinstance(spec, DiscreteActions):
            if values.shape != () or not 0 <= values < len(self._action_table):
                raise ValueError(self._not_an_action(action))
            return self._action_table[int(values)]
        if isinstance(spec, MultiDiscreteActions):
            if not self.action_space.contains(values.astype(self.action_space.dtype)):
                raise ValueError(self._not_an_action(action))
            return np.array([table[int(choice)] for choice, table in zip(values, self._action_table)])
        return np.clip(values, self.action_space.low, self.action_space.high)

    def _not_an_action(self, action, why: str = "") -> str:
        return f"action {action!r} is not in the action space {self.action_space}" + (f": {why}" if why else "")

    def step(self, action):
        if self._last_obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        self._in_values[: self._n_action_inputs] = self.action_values(action)
        if self.disturbances:
            disturbances = self._draw(self.disturbances)
            self._in_values[self._n_action_inputs :] = list(disturbances.values())
        h, instance = self.step_size, self._instance
        status = instance.set_inputs()
        if status <= fmi2.fmi2Warning:
            status = instance.do_step(self._time, h)
        self._elapsed_steps += 1
        self._time = self.start_time + self._elapsed_steps * h

        if status > fmi2.fmi2Discard:
            return self._failed(status)
        if instance.read() > fmi2.fmi2Warning:  # outputs stay readable after a Discard
            return self._failed(fmi2.fmi2Error)
        stop_request = status == fmi2.fmi2Discard or instance.stop_requested

        values = self._outputs_si()
        outputs = self._outputs_dict(values)
        reward, terms = self.step_reward(outputs, action)
        obs = self._observe(values)
        self._last_obs = obs
        terminated = stop_request or self.is_terminated(outputs)
        truncated = self.max_episode_steps is not None and self._elapsed_steps >= self.max_episode_steps
        info = {"outputs": outputs, "reward_terms": terms}
        if self.disturbances:
            info["disturbances"] = disturbances
        if stop_request:
            info["fmu_status"] = "discard" if status == fmi2.fmi2Discard else "terminate"
            info["fmu_message"] = self._last_message
        return obs, float(reward), bool(terminated), bool(truncated), info

    def _failed(self, status: int):
        """End the episode after an FMU error; the next reset starts a fresh instance."""
        self._needs_fresh_instance = True
        name = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        message = self._last_message or f"the FMU returned status {name} without a message"
        logger.warning(
            "%s: episode ended by an FMU %s at t = %g s: %s", self.model_description.modelName, name, self._time, message
        )
        obs = self._last_obs.copy()
        self._last_obs = None
        return obs, 0.0, False, True, {"fmu_error": message, "fmu_status": name}

    def _release_instance(self) -> None:
        if self._finalizer is not None:
            self._finalizer()  # runs instance.release once
            self._finalizer = None
        self._instance = None

    def close(self):
        self._release_instance()
        self._needs_fresh_instance = True
        self._last_obs = None
        super().close()
