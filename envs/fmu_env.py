"""A Gymnasium environment over any FMI 2.0 or 3.0 co-simulation FMU.

`FMUEnv` is told which FMU variables are actions, observations and parameters. Each
`step` writes the action to the FMU's inputs, advances the FMU by one communication step
(one ``doStep``) and reads the outputs back; each `reset` brings the FMU back to its start
(``fmi2Reset``/``fmi3Reset``, or a fresh instance when that fails) and sets the parameters,
which may be drawn anew from seeded distributions.

Every instance works on its own extracted copy of the FMU, because Simulink Compiler
exports keep global state: two instances loaded from one folder corrupt each other. The
copy is removed on `close()` or, failing that, when the environment is garbage collected.

Failures never crash a training run: a Discard from ``doStep`` (or an FMI 3 terminate
request) ends the episode as ``terminated``; an Error ends it as ``truncated`` (the state
is not terminal, the simulation is just lost) with the FMU's message in
``info["fmu_error"]``, and the next `reset` starts a fresh instance.

Subclasses give the task: `compute_reward` and `is_terminated` see the outputs of each
step by FMU variable name, in SI units.
"""

from __future__ import annotations

import ctypes
import difflib
import functools
import itertools
import logging
import math
import os
import shutil
import tempfile
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

import fmpy
import gymnasium as gym
import numpy as np
from fmpy import fmi2, fmi3
from fmpy.fmi1 import FMICallException
from fmpy.logging import addLoggerProxy
from fmpy.model_description import ModelDescription, ScalarVariable

logger = logging.getLogger(__name__)

_STATUS_LEVELS = [logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL, logging.INFO]
_STATUS_NAMES = ["ok", "warning", "discard", "error", "fatal", "pending"]


class FMUEnvError(ValueError):
    """The FMU or the environment description is not usable; the message says why."""


@dataclass(frozen=True)
class Uniform:
    """A parameter drawn uniformly from [low, high] at every reset."""

    low: float
    high: float

    def __post_init__(self):
        if not self.low <= self.high:
            raise FMUEnvError(f"Uniform({self.low}, {self.high}): low must not exceed high")

    def __call__(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


ParameterValue = Union[float, Callable[[np.random.Generator], float]]


@dataclass(frozen=True)
class Observation:
    """An FMU variable observed after each step; bounds default to the FMU's min/max."""

    name: str
    low: float | None = None
    high: float | None = None


@dataclass(frozen=True)
class DiscreteActions:
    """``Discrete(len(values))``: action ``k`` writes ``values[k]`` to ``inputs``."""

    inputs: Sequence[str]
    values: Sequence[Sequence[float]]


@dataclass(frozen=True)
class MultiDiscreteActions:
    """``MultiDiscrete``: component ``i`` chooses one of ``choices[i]`` for ``inputs[i]``."""

    inputs: Sequence[str]
    choices: Sequence[Sequence[float]]


@dataclass(frozen=True)
class BoxActions:
    """``Box(low, high)``: the action vector is written, clipped, to ``inputs``."""

    inputs: Sequence[str]
    low: Sequence[float]
    high: Sequence[float]


ActionSpec = Union[DiscreteActions, MultiDiscreteActions, BoxActions]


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


@functools.lru_cache(maxsize=32)
def _read_model_description(path: str, mtime_ns: int, size: int) -> ModelDescription:
    return fmpy.read_model_description(path, validate=False)


def read_model_description(fmu: str | os.PathLike) -> ModelDescription:
    path = Path(fmu)
    if not path.exists():
        raise FMUEnvError(f"FMU file {str(path)!r} does not exist")
    try:
        stat = path.stat()
        return _read_model_description(str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    except FMUEnvError:
        raise
    except Exception as error:
        raise FMUEnvError(f"{str(path)!r} is not a readable FMU: {error}") from error


def closest_matches(name: str, names: Sequence[str]) -> str:
    matches = difflib.get_close_matches(name, names, n=3, cutoff=0.4)
    return ("; closest: " + ", ".join(repr(m) for m in matches)) if matches else ""


def _float_or_none(value: Any) -> float | None:
    return None if value in (None, "") else float(value)


def _dispatch_fmi2_log(environment, instance, status, category, message):
    target = _log_targets.get(environment)
    text = (message or b"").decode(errors="replace")
    if target is not None:
        target(status, (category or b"").decode(errors="replace"), text)
    else:
        logger.log(_STATUS_LEVELS[min(max(status, 0), 5)], "%s", text)


_log_keys = itertools.count(1)
_log_targets: dict[int, Callable[[int, str, str], None]] = {}
_FMI2_LOGGER = fmi2.fmi2CallbackLoggerTYPE(_dispatch_fmi2_log)


class _Instance:
    """One FMU instance on its own extracted copy; released exactly once."""

    def __init__(
        self, fmu_path: str, md: ModelDescription, name: str, debug_logging: bool, log_message: Callable[[int, str, str], None]
    ):
        self.directory = tempfile.mkdtemp(prefix=f"fmuenv-{md.modelName}-")
        self.fmu = None
        self.states: set[int] = set()  # FMU states handed out and not yet freed
        try:
            fmpy.extract(fmu_path, unzipdir=self.directory)
            self._instantiate(md, name, debug_logging, log_message)
        except BaseException:
            self.release()
            raise

    def _instantiate(self, md, name, debug_logging, log_message):
        identifier = md.coSimulation.modelIdentifier
        if md.fmiVersion.startswith("3"):

            def fmi3_logger(env, status, category, message):
                log_message(status, (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace"))

            self.fmu = fmi3.FMU3Slave(
                guid=md.guid, unzipDirectory=self.directory, modelIdentifier=identifier, instanceName=name
            )
            self.fmu.instantiate(loggingOn=debug_logging, logMessage=fmi3_logger)
        else:
            self.callbacks = fmi2.fmi2CallbackFunctions()
            self.callbacks.logger = _FMI2_LOGGER
            self.callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
            self.callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmpy.free)
            self.callbacks.componentEnvironment = self.log_key = next(_log_keys)
            _log_targets[self.log_key] = log_message
            # a native proxy formats printf-style messages, whose variadic arguments ctypes
            # cannot see; it keeps one logger for the process, hence the dispatch by key
            addLoggerProxy(ctypes.byref(self.callbacks))
            self.fmu = fmi2.FMU2Slave(
                guid=md.guid, unzipDirectory=self.directory, modelIdentifier=identifier, instanceName=name
            )
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=debug_logging)

    def save_state(self):
        state = self.fmu.getFMUState() if hasattr(self.fmu, "getFMUState") else self.fmu.getFMUstate()
        self.states.add(state.value)
        return state

    def free_state(self, state) -> None:
        if self.fmu is not None and state.value in self.states:
            self.states.discard(state.value)
            if hasattr(self.fmu, "freeFMUState"):
                self.fmu.freeFMUState(state)
            else:
                self.fmu.freeFMUstate(state)

    def release(self):
        _log_targets.pop(getattr(self, "log_key", None), None)
        for value in list(self.states):  # before the library that allocated them goes
            self.free_state(ctypes.c_void_p(value))
        fmu, self.fmu = self.fmu, None
        if fmu is not None:
            try:
                fmu.freeInstance()
            except Exception:  # an FMU in error may refuse; the library is unloaded anyway
                logger.debug("freeInstance failed", exc_info=True)
        shutil.rmtree(self.directory, ignore_errors=True)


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
        self._fmi3 = md.fmiVersion.startswith("3")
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

        self._instance: _Instance | None = None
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

    def compute_reward(self, outputs: dict[str, float], action: Any) -> tuple[float, dict[str, float]]:
        """The reward of the step that produced ``outputs``, and its terms by name."""
        return 0.0, {}

    def is_terminated(self, outputs: dict[str, float]) -> bool:
        """Whether the state after this step is terminal."""
        return False

    # ------------------------------------------------------------------ FMU plumbing

    def _log(self, status: int, category: str, message: str) -> None:
        if status >= fmi2.fmi2Discard:
            self._last_message = message
        status = status if 0 <= status < len(_STATUS_LEVELS) else 3
        logger.log(_STATUS_LEVELS[status], "%s [%s] %s", self.model_description.modelName, category, message)

    def _new_instance(self) -> None:
        self._release_instance()
        md = self.model_description
        instance = _Instance(self.fmu_path, md, f"{md.modelName}-{id(self):x}", self.debug_logging, self._weak_log())
        self._instance = instance
        self._finalizer = weakref.finalize(self, instance.release)
        self._bind_fast_calls(instance.fmu)

    def _weak_log(self):
        # the instance's callbacks must not keep the environment alive
        ref = weakref.ref(self)

        def log(status, category, message):
            env = ref()
            if env is not None:
                env._log(status, category, message)
            else:
                logger.log(_STATUS_LEVELS[min(max(status, 0), 5)], "[%s] %s", category, message)

        return log

    def _bind_fast_calls(self, fmu) -> None:
        """Preallocated buffers, argument tuples and raw C functions for the per-step
        calls: fmpy's high-level calls rebuild their ctypes arrays on every call."""
        vr_type = fmi3.fmi3ValueReference if self._fmi3 else fmi2.fmi2ValueReference
        inputs = [*self.action_spec.inputs, *self.disturbances]
        component = ctypes.c_void_p(fmu.component)
        in_vr = (vr_type * len(inputs))(*[self._variables[n].valueReference for n in inputs])
        self._in_buffer = (ctypes.c_double * len(inputs))()
        self._in_values = np.ctypeslib.as_array(self._in_buffer)
        out_vr = (vr_type * len(self._read_names))(*[self._variables[n].valueReference for n in self._read_names])
        self._out_buffer = (ctypes.c_double * len(self._read_names))()
        self._out_values = np.ctypeslib.as_array(self._out_buffer)
        n_in, n_out = ctypes.c_size_t(len(inputs)), ctypes.c_size_t(len(self._read_names))
        # FMI 3 takes the number of values as well as the number of value references
        self._set_args = (component, in_vr, n_in, self._in_buffer) + ((n_in,) if self._fmi3 else ())
        self._get_args = (component, out_vr, n_out, self._out_buffer) + ((n_out,) if self._fmi3 else ())
        prefix = "fmi3" if self._fmi3 else "fmi2"
        # our own function pointers (indexing makes new ones; attribute access returns the
        # cached ones fmpy calls), so that their argtypes leave fmpy's calls as fmpy set them
        self._set = fmu.dll[prefix + ("SetFloat64" if self._fmi3 else "SetReal")]
        self._get = fmu.dll[prefix + ("GetFloat64" if self._fmi3 else "GetReal")]
        self._do_step = fmu.dll[prefix + "DoStep"]
        self._component = component
        if self._fmi3:
            b = ctypes.c_bool
            self._terminate = b()
            self._step_refs = (
                ctypes.byref(b()),
                ctypes.byref(self._terminate),
                ctypes.byref(b()),
                ctypes.byref(ctypes.c_double()),
            )
            self._do_step.argtypes = [
                ctypes.c_void_p,
                ctypes.c_double,
                ctypes.c_double,
                b,
                ctypes.c_void_p,
                ctypes.c_void_p,
                ctypes.c_void_p,
                ctypes.c_void_p,
            ]
        else:
            self._do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        for f in (self._set, self._get, self._do_step):
            f.restype = ctypes.c_int

    def _set_inputs(self) -> int:
        return self._set(*self._set_args)

    def _read(self) -> int:
        return self._get(*self._get_args)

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
        fmu = self._instance.fmu
        names = list(values)
        vrs = [self._variables[n].valueReference for n in names]
        numbers = [values[n] for n in names]
        if self._fmi3:
            if names:
                fmu.setFloat64(vrs, numbers)
            fmu.enterInitializationMode(startTime=self.start_time, stopTime=self.stop_time)
            fmu.exitInitializationMode()
        else:
            fmu.setupExperiment(startTime=self.start_time, stopTime=self.stop_time)
            if names:
                fmu.setReal(vrs, numbers)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()

    def _restart(self, values: dict[str, float]) -> None:
        """Bring the FMU to its start with ``values`` set: reset if possible, else anew."""
        if not self._needs_fresh_instance:
            try:
                self._instance.fmu.reset()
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
        fmu = self._instance.fmu
        (fmu.setFMUState if self._fmi3 else fmu.setFMUstate)(snapshot.fmu_state)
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
        try:
            if self._fmi3:
                self._instance.fmu.setFloat64(vrs, numbers)
            else:
                self._instance.fmu.setReal(vrs, numbers)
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
        if self._read() > fmi2.fmi2Warning:
            self._needs_fresh_instance = True
            raise FMUEnvError(f"{self.model_description.modelName}: reading the outputs failed: {self._last_message}")
        outputs = self._outputs_si()
        self._last_obs = self._observe(outputs)
        return self._last_obs, {"outputs": self._outputs_dict(outputs), "parameters": values}

    def action_values(self, action) -> np.ndarray:
        """The values an action writes to the FMU's inputs, in the order of ``inputs``."""
        spec = self.action_spec
        if isinstance(spec, DiscreteActions):
            index = int(action)
            if not 0 <= index < len(self._action_table):  # numpy would wrap -1 round to the last row
                raise ValueError(f"action {action!r} is not in the action space {self.action_space}")
            return self._action_table[index]
        if isinstance(spec, MultiDiscreteActions):
            if not self.action_space.contains(np.asarray(action, dtype=self.action_space.dtype)):
                raise ValueError(f"action {action!r} is not in the action space {self.action_space}")
            return np.array([table[int(choice)] for choice, table in zip(action, self._action_table)])
        return np.clip(action, self.action_space.low, self.action_space.high)

    def step(self, action):
        if self._last_obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        self._in_values[: self._n_action_inputs] = self.action_values(action)
        if self.disturbances:
            disturbances = self._draw(self.disturbances)
            self._in_values[self._n_action_inputs :] = list(disturbances.values())
        h = self.step_size
        status = self._set_inputs()
        if status <= fmi2.fmi2Warning:
            if self._fmi3:
                status = self._do_step(self._component, self._time, h, True, *self._step_refs)
            else:
                status = self._do_step(self._component, self._time, h, 1)
        self._elapsed_steps += 1
        self._time = self.start_time + self._elapsed_steps * h

        if status > fmi2.fmi2Discard:
            return self._failed(status)
        if self._read() > fmi2.fmi2Warning:  # outputs stay readable after a Discard
            return self._failed(fmi2.fmi2Error)
        stop_request = status == fmi2.fmi2Discard or (self._fmi3 and self._terminate.value)

        values = self._outputs_si()
        outputs = self._outputs_dict(values)
        reward, terms = self.compute_reward(outputs, action)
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
        name = _STATUS_NAMES[status] if 0 <= status < len(_STATUS_NAMES) else str(status)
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
