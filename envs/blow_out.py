"""The blow-out task of the thesis (its Section 6.1) on the blow-out FMU."""

from __future__ import annotations

from collections.abc import Mapping

import gymnasium as gym
import numpy as np

from envs.fmu_env import FMUEnv, whole_steps
from envs.specs import DiscreteActions, Observation, ParameterValue, Uniform, ValveFlow

#: Plant parameters drawn at every reset by ``BlowOutStochastic-v0``
#: (envs/fmus/BlowOut/readme.md): leakage ±30 %, valve conductance ±20 %, vessel charge
#: 5-7 bar, submergence ±0.2 m, and any initial level.
STOCHASTIC_PARAMETERS: dict[str, ParameterValue] = {
    "k_leak": Uniform(0.7 * 2.5e-8, 1.3 * 2.5e-8),
    "C_valve": Uniform(0.8 * 1.95e-9, 1.2 * 1.95e-9),
    "p_vessel_0": Uniform(5.0e5, 7.0e5),
    "z_tw": Uniform(1.3, 1.7),
    "w_start": Uniform(0.0, 0.5),
}


#: Disturbances drawn afresh at every step by ``BlowOutNoisy-v0``: the air valve fails to
#: respond in a quarter of the steps and otherwise delivers 50-150 % of its nominal flow,
#: and the tailwater stands up to 0.2 m above or below its mean (waves). Drawn every step
#: from the environment's seeded generator, they keep the plant Markov: the return
#: distribution a distributional agent learns can be the truth.
NOISY_DISTURBANCES: dict[str, ParameterValue] = {
    "valve_flow_share": ValveFlow(0.25, 0.5, 1.5),
    "tailwater_wave": Uniform(-0.2, 0.2),
}


class BlowOutEnv(FMUEnv):
    """Blow the water out of a pump-turbine runner with compressed air, and keep it out.

    The runner sits in the draft-tube cone, full of water. Opening the air valve lets
    compressed air from a finite vessel into the cushion under the head cover, which
    pushes the water level down; leakage lets it rise again, and below the cone lip air
    escapes into the tailwater. The agent should bring the level into the band
    [0.28, 0.79] w_max quickly and hold it there with as little air and as few valve
    switches as possible.

    Observation, ``Box(0, 1, (3,))`` (SI units with ``normalize_obs=False``):

    | index | FMU variable | meaning | range |
    |---|---|---|---|
    | 0 | ``water_level`` | water level w above the cone lip | [0, 0.5] m |
    | 1 | ``air_mass_total`` | air blown in since the start | [0, 0.25] kg |
    | 2 | ``prev_air_valve_cmd`` | the previous action | {0, 1} |
    | last | time since the start, only with ``max_time=T`` (after any parameters) | | [0, T] s |

    Action, ``Discrete(2)``: the air valve command (``air_valve_cmd``) for the next
    second, 0 closed or 1 open. The valve strokes with a 0.3 s time constant.

    Reward (thesis Section 6.1), ``w1 r_level + w2 r_air + w3 r_switch`` with the level
    after the step: ``r_level`` is 1 inside the band, -1 below it and ``-w`` (in metres)
    above it; ``r_air = -a``; ``r_switch = -1`` when the action differs from the previous
    one. The weighted terms are in ``info["reward_terms"]`` as ``water_level``, ``air``
    and ``switch``; all FMU outputs are in ``info["outputs"]``.

    Start: runner full (w = w_max), no air blown in, vessel charged to 6 bar, valve
    closed. ``BlowOutStochastic-v0`` draws leakage, valve conductance, vessel pressure,
    submergence and the initial level at every reset (`STOCHASTIC_PARAMETERS`), once per
    episode and hidden from the agent unless ``observe_parameters=True`` appends them to
    the observation (each scaled to [0, 1] by its range, in the order of
    `STOCHASTIC_PARAMETERS`, 8 values in all with the three above); ``BlowOutNoisy-v0`` instead disturbs the valve's
    flow and the tailwater afresh at every step (`NOISY_DISTURBANCES`, FMU inputs
    ``valve_flow_share`` and ``tailwater_wave``), so that the plant stays Markov.

    End: truncation after 120 steps of 1 s (the registered ``TimeLimit``); the task has
    no terminal state. The agents bootstrap through the truncation, so what they learn is the
    return of holding the level on past 120 s, in states no episode reached. With
    ``max_time=T`` the episode instead ends at T seconds as a terminal state and the time is
    appended to the observation (scaled by [0, T]): a finite-horizon task, whose return from
    any observation is that of the seconds left (pass T equal to the time limit, or raise the
    limit with ``max_episode_steps``). An FMU failure ends the episode early (see `FMUEnv`).

    Args:
        fmu: an FMU to drive instead of the project's own (e.g. a Simulink export of the
            real model); ``variable_names`` maps the names above onto its names.
        w1, w2, w3: reward weights of the level, air and switch terms.
        level_min, level_max: the band, as fractions of ``w_max``.
        w_max: cone height in metres (the level of a full runner).
        parameters: FMU parameters to set at every reset (values or distributions),
            by the names above.
        disturbances: FMU inputs to set before every step (values or distributions drawn
            each step), by the names above; see `FMUEnv`.
        variable_names: our variable name -> the FMU's, for FMUs that name them otherwise.
        observation_bounds: our observation name -> (low, high) in SI units, where the
            FMU declares no min/max.
        max_time: end the episode at this time (s) as a terminal state and observe the time
            (None: no end of its own).
        normalize_obs, step_size, observe_parameters: see `FMUEnv`.
    """

    def __init__(
        self,
        fmu: str | None = None,
        *,
        w1: float = 1.0,
        w2: float = 0.2,
        w3: float = 0.8,
        level_min: float = 0.28,
        level_max: float = 0.79,
        w_max: float = 0.5,
        parameters: Mapping[str, ParameterValue] | None = None,
        variable_names: Mapping[str, str] | None = None,
        observation_bounds: Mapping[str, tuple[float, float]] | None = None,
        normalize_obs: bool = True,
        step_size: float = 1.0,
        disturbances: Mapping[str, ParameterValue] | None = None,
        observe_parameters: bool = False,
        max_time: float | None = None,
    ):
        names = dict(variable_names or {})

        def fmu_name(ours: str) -> str:
            return names.get(ours, ours)

        bounds = dict(observation_bounds or {})
        observations = [
            Observation(fmu_name(n), *bounds.get(n, (None, None)))
            for n in ("water_level", "air_mass_total", "prev_air_valve_cmd")
        ]
        if fmu is None:
            # imported here, not at the top, so that `python -m envs.build` (which imports
            # this package first) does not find itself imported twice
            from envs.build import fmu_path

            fmu = fmu_path("BlowOut")
        episode_steps = None if max_time is None else whole_steps(max_time, step_size)
        super().__init__(
            fmu,
            observations=observations,
            actions=DiscreteActions([fmu_name("air_valve_cmd")], [[0.0], [1.0]]),
            step_size=step_size,
            parameters={fmu_name(k): v for k, v in (parameters or {}).items()},
            normalize_obs=normalize_obs,
            disturbances={fmu_name(k): v for k, v in (disturbances or {}).items()},
            observe_parameters=observe_parameters,
        )
        self.w1, self.w2, self.w3 = w1, w2, w3
        self.level_min, self.level_max, self.w_max = level_min, level_max, w_max
        self._level_name = fmu_name("water_level")
        self._prev_action_name = fmu_name("prev_air_valve_cmd")
        self._previous_action = 0
        # per-step bounds of each weighted term, for algorithms that size a support
        terms = [sorted((-w1, w1)), sorted((-w2, 0.0)), sorted((-w3, 0.0))]
        self.reward_range = (sum(t[0] for t in terms), sum(t[1] for t in terms))
        self.max_time = max_time
        if max_time is not None:
            self.episode_steps = episode_steps
            space = self.observation_space
            low, high = (0.0, 1.0) if normalize_obs else (0.0, max_time)
            self.observation_space = gym.spaces.Box(
                np.append(space.low, low).astype(np.float32), np.append(space.high, high).astype(np.float32)
            )

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self._previous_action = int(round(info["outputs"].get(self._prev_action_name, 0.0)))
        return obs, info

    def _observe(self, values):
        obs = super()._observe(values)
        if self.max_time is None:
            return obs
        elapsed = self.time - self.start_time
        return np.append(obs, np.float32(elapsed / self.max_time if self.normalize_obs else elapsed))

    def is_terminated(self, outputs):
        return self.max_time is not None and self._elapsed_steps >= self.episode_steps

    def task_state(self):
        return self._previous_action

    def restore_task_state(self, state):
        self._previous_action = state

    def step_reward(self, outputs, action):
        action = int(action)
        level = outputs[self._level_name]
        fraction = level / self.w_max
        if fraction < self.level_min:
            r_level = -1.0
        elif fraction <= self.level_max:
            r_level = 1.0
        else:
            r_level = -level
        r_switch = -1.0 if action != self._previous_action else 0.0
        self._previous_action = action
        terms = {"water_level": self.w1 * r_level, "air": self.w2 * -action, "switch": self.w3 * r_switch}
        return terms["water_level"] + terms["air"] + terms["switch"], terms
