"""Pump-turbine environments over FMI co-simulation FMUs.

Importing the package registers the Gymnasium ids:

- ``BlowOut-v0``: the blow-out task of the thesis (120 steps of 1 s)
- ``BlowOutStochastic-v0``: the same with plant parameters and initial level drawn at reset
- ``BlowOutNoisy-v0``: the same with the valve's flow and the tailwater disturbed at every step
- ``PumpStartUp-v0``: the pump start-up task of the thesis (0.2 s steps, at most 150 s)
- ``PumpStartUpStochastic-v0``: the same with plant parameters drawn at reset
- ``PumpStartUpNoisy-v0``: the same with the air valve's flow, the headwater and the converter's
  torque disturbed at every step
- ``FMU-v0``: any co-simulation FMU from a description file,
  ``gym.make("FMU-v0", description="my_plant.toml")``
"""

import gymnasium as gym

from envs.blow_out import NOISY_DISTURBANCES as _BLOW_OUT_NOISY
from envs.blow_out import STOCHASTIC_PARAMETERS as _BLOW_OUT_STOCHASTIC
from envs.fmu_env import FMUEnv
from envs.pump_start_up import NOISY_DISTURBANCES as _PUMP_START_UP_NOISY
from envs.pump_start_up import STOCHASTIC_PARAMETERS as _PUMP_START_UP_STOCHASTIC
from envs.specs import BoxActions, DiscreteActions, FMUEnvError, MultiDiscreteActions, Observation, Uniform
from envs.vector import make_env, make_vector_env, return_bounds
from envs.workers import ProcessVectorEnv, record_crashes
from envs.wrappers import ActionRepeat

__all__ = [
    "ActionRepeat",
    "FMUEnv",
    "FMUEnvError",
    "Observation",
    "DiscreteActions",
    "MultiDiscreteActions",
    "BoxActions",
    "Uniform",
    "make_env",
    "make_vector_env",
    "ProcessVectorEnv",
    "record_crashes",
    "return_bounds",
]

gym.register("BlowOut-v0", entry_point="envs.blow_out:BlowOutEnv", max_episode_steps=120)
gym.register(
    "BlowOutStochastic-v0",
    entry_point="envs.blow_out:BlowOutEnv",
    max_episode_steps=120,
    kwargs={"parameters": _BLOW_OUT_STOCHASTIC},
)
gym.register(
    "BlowOutNoisy-v0", entry_point="envs.blow_out:BlowOutEnv", max_episode_steps=120, kwargs={"disturbances": _BLOW_OUT_NOISY}
)
gym.register("FMU-v0", entry_point="envs.description:DescribedFMUEnv")

# no TimeLimit: the pump start-up ends at its max_time by itself, as a terminal state
gym.register("PumpStartUp-v0", entry_point="envs.pump_start_up:PumpStartUpEnv")
gym.register(
    "PumpStartUpStochastic-v0",
    entry_point="envs.pump_start_up:PumpStartUpEnv",
    kwargs={"parameters": _PUMP_START_UP_STOCHASTIC},
)
gym.register(
    "PumpStartUpNoisy-v0", entry_point="envs.pump_start_up:PumpStartUpEnv", kwargs={"disturbances": _PUMP_START_UP_NOISY}
)
