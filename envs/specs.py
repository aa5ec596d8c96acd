"""What an `FMUEnv` is told: the specs of its observations, actions and drawn parameters,
and the reading of an FMU's model description, with the error every bad input raises."""

from __future__ import annotations

import difflib
import functools
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import fmpy
import numpy as np
from fmpy.model_description import ModelDescription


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


@dataclass(frozen=True)
class ValveFlow:
    """The share of its nominal flow the air valve delivers in a step: nothing with probability
    ``p_stuck`` (the valve does not respond to its command), else uniform in [low, high]
    (supply pressure and stroke)."""

    p_stuck: float
    low: float
    high: float

    def __call__(self, rng: np.random.Generator) -> float:
        return 0.0 if rng.random() < self.p_stuck else float(rng.uniform(self.low, self.high))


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
