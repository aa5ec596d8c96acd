"""One FMU instance behind one interface for FMI 2.0 and 3.0, as FMPy keeps a class per version.

`open_instance` extracts the FMU into a folder of its own (Simulink Compiler exports keep global
state, so two instances must never share a copy) and instantiates it. The instance then offers
what `FMUEnv` needs, whatever the version: `initialize`, `reset`, `bind` (preallocated buffers
and raw C functions for the per-step calls, since fmpy's high-level calls rebuild their ctypes
arrays on every call), `set_inputs`, `do_step`, `read`, `set_reals` and FMU state snapshots.
Statuses are FMI 2.0's numbers, which FMI 3.0 shares.
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import shutil
import tempfile
from collections.abc import Callable, Sequence

import fmpy
import numpy as np
from fmpy import fmi2, fmi3
from fmpy.logging import addLoggerProxy
from fmpy.model_description import ModelDescription

logger = logging.getLogger(__name__)

STATUS_LEVELS = [logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL, logging.INFO]
STATUS_NAMES = ["ok", "warning", "discard", "error", "fatal", "pending"]

LogMessage = Callable[[int, str, str], None]


def _dispatch_fmi2_log(environment, instance, status, category, message):
    target = _log_targets.get(environment)
    text = (message or b"").decode(errors="replace")
    if target is not None:
        target(status, (category or b"").decode(errors="replace"), text)
    else:
        logger.log(STATUS_LEVELS[min(max(status, 0), 5)], "%s", text)


_log_keys = itertools.count(1)
_log_targets: dict[int, LogMessage] = {}
_FMI2_LOGGER = fmi2.fmi2CallbackLoggerTYPE(_dispatch_fmi2_log)


class FMUInstance:
    """One FMU instance on its own extracted copy; released exactly once."""

    def __init__(self, fmu_path: str, md: ModelDescription, name: str, debug_logging: bool, log_message: LogMessage):
        self.directory = tempfile.mkdtemp(prefix=f"fmuenv-{md.modelName}-")
        self.fmu = None
        self.states: set[int] = set()  # FMU states handed out and not yet freed
        try:
            fmpy.extract(fmu_path, unzipdir=self.directory)
            self._instantiate(md, name, debug_logging, log_message)
        except BaseException:
            self.release()
            raise

    def _instantiate(self, md: ModelDescription, name: str, debug_logging: bool, log_message: LogMessage) -> None:
        raise NotImplementedError

    def bind(self, input_references: Sequence[int], output_references: Sequence[int]) -> None:
        """Preallocate the per-step calls: `inputs` is written by `set_inputs`, `outputs` filled by `read`."""
        vr_type, prefix = self._vr_type, self._prefix
        self.component = ctypes.c_void_p(self.fmu.component)
        n_in, n_out = len(input_references), len(output_references)
        in_buffer, out_buffer = (ctypes.c_double * n_in)(), (ctypes.c_double * n_out)()
        self.inputs, self.outputs = np.ctypeslib.as_array(in_buffer), np.ctypeslib.as_array(out_buffer)
        in_args = (self.component, (vr_type * n_in)(*input_references), ctypes.c_size_t(n_in), in_buffer)
        out_args = (self.component, (vr_type * n_out)(*output_references), ctypes.c_size_t(n_out), out_buffer)
        self._set_args, self._get_args = in_args + self._value_count(n_in), out_args + self._value_count(n_out)
        # our own function pointers (indexing makes new ones; attribute access returns the
        # cached ones fmpy calls), so that their argtypes leave fmpy's calls as fmpy set them
        self._set = self.fmu.dll[prefix + self._real_setter]
        self._get = self.fmu.dll[prefix + self._real_getter]
        self._do_step = self.fmu.dll[prefix + "DoStep"]
        self._bind_do_step()
        for function in (self._set, self._get, self._do_step):
            function.restype = ctypes.c_int

    def set_inputs(self) -> int:
        return self._set(*self._set_args)

    def read(self) -> int:
        return self._get(*self._get_args)

    def reset(self) -> None:
        self.fmu.reset()

    def release(self) -> None:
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


class FMI2Instance(FMUInstance):
    _vr_type, _prefix, _real_setter, _real_getter = fmi2.fmi2ValueReference, "fmi2", "SetReal", "GetReal"
    stop_requested = False  # FMI 2.0 asks to stop with a Discard

    def _instantiate(self, md, name, debug_logging, log_message):
        self.callbacks = fmi2.fmi2CallbackFunctions()
        self.callbacks.logger = _FMI2_LOGGER
        self.callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self.callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self.callbacks.componentEnvironment = self.log_key = next(_log_keys)
        _log_targets[self.log_key] = log_message
        # a native proxy formats printf-style messages, whose variadic arguments ctypes
        # cannot see; it keeps one logger for the process, hence the dispatch by key
        addLoggerProxy(ctypes.byref(self.callbacks))
        identifier = md.coSimulation.modelIdentifier
        self.fmu = fmi2.FMU2Slave(guid=md.guid, unzipDirectory=self.directory, modelIdentifier=identifier, instanceName=name)
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=debug_logging)

    @staticmethod
    def _value_count(n: int) -> tuple:
        return ()

    def _bind_do_step(self) -> None:
        self._do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]

    def do_step(self, time: float, h: float) -> int:
        return self._do_step(self.component, time, h, 1)

    def initialize(self, references: Sequence[int], values: Sequence[float], start_time: float, stop_time) -> None:
        self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
        if references:
            self.fmu.setReal(references, values)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set_reals(self, references: Sequence[int], values: Sequence[float]) -> None:
        self.fmu.setReal(references, values)

    def save_state(self):
        state = self.fmu.getFMUstate()
        self.states.add(state.value)
        return state

    def restore_state(self, state) -> None:
        self.fmu.setFMUstate(state)

    def free_state(self, state) -> None:
        if self.fmu is not None and state.value in self.states:
            self.states.discard(state.value)
            self.fmu.freeFMUstate(state)


class FMI3Instance(FMUInstance):
    _vr_type, _prefix, _real_setter, _real_getter = fmi3.fmi3ValueReference, "fmi3", "SetFloat64", "GetFloat64"

    def _instantiate(self, md, name, debug_logging, log_message):
        def fmi3_logger(env, status, category, message):
            log_message(status, (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace"))

        identifier = md.coSimulation.modelIdentifier
        self.fmu = fmi3.FMU3Slave(guid=md.guid, unzipDirectory=self.directory, modelIdentifier=identifier, instanceName=name)
        self.fmu.instantiate(loggingOn=debug_logging, logMessage=fmi3_logger)

    @staticmethod
    def _value_count(n: int) -> tuple:
        return (ctypes.c_size_t(n),)  # FMI 3 takes the number of values as well as of value references

    def _bind_do_step(self) -> None:
        b = ctypes.c_bool
        self._terminate = b()
        self._step_refs = (
            ctypes.byref(b()),
            ctypes.byref(self._terminate),
            ctypes.byref(b()),
            ctypes.byref(ctypes.c_double()),
        )
        self._do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, b] + [ctypes.c_void_p] * 4

    def do_step(self, time: float, h: float) -> int:
        return self._do_step(self.component, time, h, True, *self._step_refs)

    @property
    def stop_requested(self) -> bool:
        """Whether the last step asked to terminate the simulation (fmi3DoStep's terminateSimulation)."""
        return self._terminate.value

    def initialize(self, references: Sequence[int], values: Sequence[float], start_time: float, stop_time) -> None:
        if references:
            self.fmu.setFloat64(references, values)
        self.fmu.enterInitializationMode(startTime=start_time, stopTime=stop_time)
        self.fmu.exitInitializationMode()

    def set_reals(self, references: Sequence[int], values: Sequence[float]) -> None:
        self.fmu.setFloat64(references, values)

    def save_state(self):
        state = self.fmu.getFMUState()
        self.states.add(state.value)
        return state

    def restore_state(self, state) -> None:
        self.fmu.setFMUState(state)

    def free_state(self, state) -> None:
        if self.fmu is not None and state.value in self.states:
            self.states.discard(state.value)
            self.fmu.freeFMUState(state)


def open_instance(fmu_path: str, md: ModelDescription, name: str, debug_logging: bool, log_message: LogMessage) -> FMUInstance:
    """An instance of the FMU's version on a fresh extracted copy of it."""
    kind = FMI3Instance if md.fmiVersion.startswith("3") else FMI2Instance
    return kind(fmu_path, md, name, debug_logging, log_message)
