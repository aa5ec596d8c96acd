"""The pump start-up task of the thesis (its Section 6.2) on the pump start-up FMU."""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import gymnasium as gym
import numpy as np

from envs.fmu_env import FMUEnv, whole_steps
from envs.specs import DiscreteActions, FMUEnvError, MultiDiscreteActions, Observation, ParameterValue, Uniform, ValveFlow

#: The 19 observed FMU outputs, in the order of the thesis's Table 6.1.
OBSERVATIONS: tuple[str, ...] = (
    "ball_valve_position",
    "rotational_speed",
    "torque",
    "synced",
    "flow_rate",
    "flow_rate_target",
    "guide_vane_opening",
    "level_switch_max",
    "air_mass_flow",
    "air_valve_position",
    "simulation_time",
    "level_switch_min",
    "air_mass_total",
    "max_pressure",
    "air_valve_switch",
    "head",
    "episode_done",
    "ball_valve_switch",
    "guide_vane_action",
)
#: The FMU inputs the four action components drive, and the values each can take.
ACTION_INPUTS: tuple[str, ...] = ("air_valve_cmd", "guide_vane_cmd", "speed_switch_cmd", "ball_valve_cmd")
ACTION_CHOICES: tuple[tuple[float, ...], ...] = ((0.0, 1.0), (-1.0, 0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
N_JOINT_ACTIONS = 24


def encode_action(air_valve: int, guide_vanes: int, speed_switch: int, ball_valve: int) -> int:
    """The ``Discrete(24)`` index of a command: ``12 air + 4 (gv + 1) + 2 speed + ball``.

    ``air_valve``, ``speed_switch``, ``ball_valve`` are 0 or 1, ``guide_vanes`` is -1
    (close a step), 0 (hold) or +1 (open a step)."""
    if air_valve not in (0, 1) or guide_vanes not in (-1, 0, 1) or speed_switch not in (0, 1) or ball_valve not in (0, 1):
        raise ValueError(
            f"not a pump start-up command: air_valve={air_valve}, "
            f"guide_vanes={guide_vanes}, speed_switch={speed_switch}, "
            f"ball_valve={ball_valve}"
        )
    return 12 * air_valve + 4 * (guide_vanes + 1) + 2 * speed_switch + ball_valve


def decode_action(action: int) -> tuple[int, int, int, int]:
    """``(air_valve, guide_vanes, speed_switch, ball_valve)`` of a ``Discrete(24)`` index."""
    k = int(action)
    if not 0 <= k < N_JOINT_ACTIONS:
        raise ValueError(f"joint action {action} is not in 0..{N_JOINT_ACTIONS - 1}")
    return k // 12, (k // 4) % 3 - 1, (k // 2) % 2, k % 2


#: The FMU input values of each joint action, row k = decode_action(k).
JOINT_ACTION_TABLE: tuple[tuple[float, ...], ...] = tuple(
    tuple(float(v) for v in decode_action(k)) for k in range(N_JOINT_ACTIONS)
)

# ---------------------------------------------------------------------------- reward weights
#
# The reward is counted in units of the value of one second of the unit's production at
# rated power (symbol u): the rated hydraulic input power P_r = rho g Q_r H_r / eta_r =
# 30.0 kW of the lab unit, valued at the price c of the energy it stores. With start-up
# energy, compressor energy and imbalances bought at that same price c, every weight is
# a physical quantity divided by P_r (or by P_r times one second), and the absolute price
# drops out: at 100 EUR/MWh, 1 u is 0.00083 EUR on the lab rig and 3.6 EUR for a 130 MW
# prototype unit (the Kuehtai machine the rig stands in for), the scale at which the
# wear and shutdown costs are estimated:
# - ball valve: an overhaul of the spherical valve (seals, trunnion bearings, servomotor)
#   of the order of 0.5 MEUR every ~10^4 operations, 50 EUR or ~14 u an operation: 10 u
# - air valve: a pneumatic valve, ~1/10 of that: 1 u
# - guide vanes: regulating ring, vane bushings and servomotor, ~0.1 u per step of 1 % of
#   the stroke (a full opening, 100 steps, costs as much as a ball valve operation)
# - a trip: the emergency shutdown is followed by a restart (coast-down, re-watering,
#   recharging the air vessel, a new sequence) of about 5 min: 300 u
# - more air than one start may draw (40 g, 28 % of the 143 g the vessel holds at 6 bar,
#   leaving it at 4.3 bar): the vessel must be recharged before the next start, about a
#   minute of lost availability: 60 u

#: rated hydraulic input power of the lab unit, rho g Q_r H_r / eta_r, W
#: (envs/fmus/PumpStartUp/readme.md)
P_RATED = 998.0 * 9.81 * 0.090 * 30.0 / 0.88
#: isothermal compression work of the vessel air (6 bar from 1.013 bar at 293 K) over a
#: compressor efficiency of 0.6, J/kg
AIR_SPECIFIC_ENERGY = 287.05 * 293.15 * math.log(6.0e5 / 1.013e5) / 0.6

W1_ENERGY = 1.0 / P_RATED  # u/J: start-up energy at the price of production
W2_OPPORTUNITY = 1.0  # u/s: one second of lost production, by definition
W3_AIR = AIR_SPECIFIC_ENERGY / P_RATED  # u/kg: compressor energy of the air blown in (8.3)
W4_BALL_VALVE = 10.0  # u per ball valve operation
W5_AIR_VALVE = 1.0  # u per air valve operation
W6_GUIDE_VANES = 0.1  # u per step the guide vanes move
W7_FLOW_IN_BAND = -1.0 / 0.090  # u/s per m3/s: only the imbalance |dQ| / Q_r is paid
W8_FLOW_OFF_TARGET = 998.0 * 9.81 / (0.88 * P_RATED)  # u/s per (m3/s m): pumping power, unpaid
W9_TIMEOUT = 1.0  # u/s of the episode, lost again by an aborted start
SHUTDOWN_PENALTY = 300.0  # u: a trip
AIR_VOLUME_MAX = 0.040  # kg: the air one start may draw from the vessel
AIR_VOLUME_PENALTY = 60.0  # u: recharging the vessel before the next start
#: half the span of the flow error observation (``observe_flow_error``), as a fraction of
#: the target flow: +-10 % maps onto [0, 1], the done band of +-2 % onto a fifth of it
FLOW_ERROR_SPAN = 0.10

#: Plant parameters drawn at every reset by ``PumpStartUpStochastic-v0``: the blow-out
#: model's leakage +-30 %, valve conductance +-20 %, vessel charge 5-7 bar and
#: submergence +-0.2 m, the priming vent +-30 % and the headwater level (static head)
#: +-0.5 m. The start stays a full runner at rest.
STOCHASTIC_PARAMETERS: dict[str, ParameterValue] = {
    "k_leak": Uniform(0.7 * 2.5e-8, 1.3 * 2.5e-8),
    "C_valve": Uniform(0.8 * 1.95e-9, 1.2 * 1.95e-9),
    "p_vessel_0": Uniform(5.0e5, 7.0e5),
    "z_tw": Uniform(1.3, 1.7),
    "k_vent": Uniform(0.7 * 4.0e-7, 1.3 * 4.0e-7),
    "H_st": Uniform(27.0, 28.0),
}


@dataclass(frozen=True)
class ConverterTorque:
    """The share of its torque limit the static frequency converter can deliver in a step:
    ``dip_share`` with probability ``p_dip`` (a momentary loss of torque), else all of it."""

    p_dip: float
    dip_share: float

    def __call__(self, rng: np.random.Generator) -> float:
        return self.dip_share if rng.random() < self.p_dip else 1.0


#: Disturbances drawn afresh at every step by ``PumpStartUpNoisy-v0``: the air valve fails to
#: respond in a quarter of the steps and otherwise delivers 50-150 % of its nominal flow (as
#: on ``BlowOutNoisy-v0``), the headwater stands up to 0.5 m above or below its mean (waves
#: on the upper reservoir), and in one step in five the converter can give only half its
#: torque. Drawn every step from the environment's seeded generator, they keep the plant
#: Markov (its observation hides the hold's timer but for ``observe_flow_target_time``).
NOISY_DISTURBANCES: dict[str, ParameterValue] = {
    "valve_flow_share": ValveFlow(0.25, 0.5, 1.5),
    "headwater_wave": Uniform(-0.5, 0.5),
    "converter_torque_share": ConverterTorque(0.2, 0.5),
}


class TaskOutputs(NamedTuple):
    """The FMU outputs that the reward and the end of an episode read, in SI units."""

    rotational_speed: float
    torque: float
    synced: float
    flow_rate: float
    head: float
    air_mass_flow: float
    air_mass_total: float
    level_switch_min: float
    max_pressure: float
    episode_done: float
    air_valve_switch: float
    ball_valve_switch: float
    guide_vane_action: float


class PumpStartUpEnv(FMUEnv):
    """Start a pump-turbine from standstill to synchronized pumping at the target flow.

    The runner stands full of water in the draft tube; the ball valve to the headwater
    pipe and the guide vanes are closed. The expert sequence: blow the water out of the
    runner with compressed air (air valve), spin the unit up in air with the static
    frequency converter (speed switch) until it synchronizes with the grid at 1500 rpm,
    stop blowing so that the priming vent re-waters the runner, open the ball valve,
    then open the guide vanes step by step until the flow reaches 0.090 m³/s, and hold
    it there for 15 s. Spinning up with water in the runner needs more torque than the
    converter has (it stalls near 1300 rpm); too much air drops the level below the
    minimum switch; guide vanes open against a closed ball valve, or the ball valve
    closed under flow, push the head over the 36 m trip. (Lab scale; the model is
    described in envs/fmus/PumpStartUp/readme.md.)

    Observation, ``Box(0, 1, (19,))``: the 19 states of the thesis's Table 6.1, each
    scaled by the range the FMU declares (flags stay 0/1); ``normalize_obs=False``
    gives SI units instead (the speed then in rad/s). `decode_observation` turns an
    observation back into SI values by name.

    | index | FMU variable | meaning | range |
    |---|---|---|---|
    | 0 | ``ball_valve_position`` | ball valve position, closed ... open | [0, 1] |
    | 1 | ``rotational_speed`` | runner speed | [0, 1650] rpm |
    | 2 | ``torque`` | hydraulic load torque | [0, 300] N m |
    | 3 | ``synced`` | synchronized with the grid | {0, 1} |
    | 4 | ``flow_rate`` | flow rate (negative: reverse flow) | [-0.2, 0.2] m³/s |
    | 5 | ``flow_rate_target`` | flow within 2 % of the target | {0, 1} |
    | 6 | ``guide_vane_opening`` | guide vane opening | [0, 0.02] m |
    | 7 | ``level_switch_max`` | runner blown out (w ≤ 0.79 w_max) | {0, 1} |
    | 8 | ``air_mass_flow`` | air blown in per second | [0, 0.002] kg/s |
    | 9 | ``air_valve_position`` | air valve stroke | [0, 1] |
    | 10 | ``simulation_time`` | time | [0, 150] s |
    | 11 | ``level_switch_min`` | level below the minimum (w < 0.28 w_max) | {0, 1} |
    | 12 | ``air_mass_total`` | air blown in so far ("air volume") | [0, 0.15] kg |
    | 13 | ``max_pressure`` | max-pressure trip | {0, 1} |
    | 14 | ``air_valve_switch`` | air valve command changed this step | {0, 1} |
    | 15 | ``head`` | spiral-case head ("height") | [0, 50] m |
    | 16 | ``episode_done`` | start-up complete | {0, 1} |
    | 17 | ``ball_valve_switch`` | ball valve command changed this step | {0, 1} |
    | 18 | ``guide_vane_action`` | guide vanes moved this step | {0, 1} |

    ``observe_flow_error=True`` appends a 20th observation, the flow's deviation from its
    target, ``(Q - Q_target) / (0.1 Q_target)`` clipped to [-1, 1] and scaled to [0, 1]
    (in SI units: ``Q - Q_target``, m³/s, within +-10 % of the target). Why: the flow
    controller of a plant acts on the deviation from its set point, and in the thesis's 19
    states the done band of +-2 % (+-1.8 l/s) is 0.9 % of the flow's observed range
    (+-0.2 m³/s), a difference a small network hardly resolves, so an agent that holds the
    flow just outside the band never finishes.

    ``observe_flow_target_time=True`` appends, after it, how long the flow has been at its
    target in a row (the FMU output ``flow_target_time``) as a share of the ``t_done``
    that ends the start-up, in [0, 1] (in seconds with ``normalize_obs=False``). Why:
    without it the 19 states do not tell how far the 15 s hold has gone, so on
    ``PumpStartUpNoisy-v0`` the observation is not Markov over the last 25 decisions, and
    a return distribution learnt by bootstrapping is not the greedy policy's there
    (BENCHMARKS.md §5). The timers of synchronization (1 s) and of the pressure trip (2 s)
    stay hidden.

    Action, one command every 0.2 s for the four actuators: air valve 0 closed / 1 open;
    guide vanes -1 close / 0 hold / +1 open (1 % of the full opening per step); speed
    switch 0 off / 1 on (the converter ramps the speed up in 30 s; no effect once
    synchronized); ball valve 0 close / 1 open (10 s full stroke). By default one
    ``Discrete(24)`` joint action for the DQN-family agents, with
    ``k = 12 air + 4 (gv + 1) + 2 speed + ball`` (`encode_action`, `decode_action`);
    ``action_space="multi_discrete"`` gives ``MultiDiscrete([2, 3, 2, 2])`` with the
    guide vane component 0, 1, 2 for -1, 0, +1. `command` builds an action of either
    kind.

    Reward (thesis Section 6.2), per step of dt = 0.2 s, from the FMU outputs after it::

        dt [f.r.r - w1 torque speed - w2 - w3 air_mass_flow]
          - w4 ball_valve_switch - w5 air_valve_switch - w6 guide_vane_action
          - air_volume - shutdown + timeout

    with f.r.r = w7 |Q_target - Q| inside the band |Q_target - Q| <= flow_band
    (0.001 m³/s) and -w8 |Q| head outside it. Torque times speed is in watts (speed in
    rad/s) and counts only before synchronization: after it the thesis's model reports
    zero torque, and the pumping power is the production, not a start-up cost. The flow
    enters the off-target term as |Q|, so that reverse flow costs too. ``air_volume`` is
    a one-time ``air_volume_penalty`` on the step the air blown in first exceeds
    ``air_volume_max``; ``shutdown`` a one-time ``shutdown_penalty`` on a trip (level
    switch min or max pressure); ``timeout = -max_time w9`` on the step that reaches
    ``max_time`` unfinished. Each term is in ``info["reward_terms"]`` (``flow_rate``,
    ``energy``, ``opportunity``, ``air``, ``ball_valve_switch``, ``air_valve_switch``,
    ``guide_vane_action``, ``air_volume``, ``shutdown``, ``timeout``), signed as it
    enters the reward; all FMU outputs (SI units) are in ``info["outputs"]``.

    The default weights price everything in seconds of rated production (the module's
    ``W1_ENERGY`` ... ``AIR_VOLUME_PENALTY`` give the arithmetic): w2 = 1 per second of
    delay; w1 = 1/P_r, start-up energy at the price of production; w3 = compressor
    energy per kilogram of air (8.3 per kg); w4 = 10, w5 = 1, w6 = 0.1 per operation
    of ball valve, air valve and guide vane step (maintenance cost per operation);
    w7 = -1/Q_r: inside the band only the imbalance is paid; w8 = rho g/(eta_r P_r):
    outside it the pumping power is spent without delivering the service (1 per second
    at rated flow and head); w9 = 1: an aborted start loses its 150 s again; a trip
    costs 300 (a restart, about five minutes); drawing more than 40 g of air costs 60
    (recharging the vessel). With them the manual expert sequence scores about -107, doing
    nothing -300, any tripping policy below -300, and every second sooner at the target
    is worth about 1 (see ``scripts/expert_baseline.py``).

    Start: runner full of water (w = w_max), at rest, ball valve and guide vanes
    closed, air valve closed, vessel at 6 bar. ``PumpStartUpStochastic-v0`` draws
    leakage, air valve conductance, vessel pressure, tailwater and headwater levels and
    the vent at every reset (`STOCHASTIC_PARAMETERS`); ``PumpStartUpNoisy-v0`` instead
    disturbs the air valve's flow, the headwater and the converter's torque afresh at every
    step (`NOISY_DISTURBANCES`, FMU inputs ``valve_flow_share``, ``headwater_wave`` and
    ``converter_torque_share``), so that the plant stays Markov (its observation comes closer to it with
    ``observe_flow_target_time=True``).

    End: ``terminated`` when the start-up is done (synchronized, ball valve open and the
    flow at the target for 15 s in a row: ``episode_done``), on a trip (level switch
    min or max pressure, with the shutdown penalty), or at ``max_time`` (150 s, 750
    steps of 0.2 s) with the timeout penalty and ``info["timeout"] = True``. The end at
    ``max_time`` is a terminal state, not a truncation: the time is observed, so an
    agent must not bootstrap past it (the environment keeps its own limit; the ids
    register no ``TimeLimit``). The observed time is scaled by ``[0, max_time]``. An
    FMU failure ends the episode early as ``truncated`` (see `FMUEnv`). ``info["is_success"]``
    (Stable-Baselines3's key) is true once the start-up is done.

    Args:
        fmu: an FMU to drive instead of the project's own (e.g. a Simulink export of the
            real model); ``variable_names`` maps the names above onto its names.
        action_space: ``"discrete"`` (``Discrete(24)``) or ``"multi_discrete"``.
        w1 ... w9: reward weights (see above; units u/J, u/s, u/kg, u per operation,
            u/s per m³/s, u/s per m³/s m, u/s).
        target_flow_rate: Q_target of the flow-rate reward, m³/s.
        flow_band: the band of the flow-rate reward, m³/s (the thesis's 0.001).
        air_volume_max, air_volume_penalty: the critical air mass (kg) and its penalty.
        shutdown_penalty: the penalty of a trip.
        max_time: episode length in seconds.
        parameters: FMU parameters to set at every reset (values or distributions), by
            the names above.
        disturbances: FMU inputs to set before every step (values or distributions drawn
            each step), by the names above; see `FMUEnv`.
        variable_names: our variable name -> the FMU's, for FMUs that name them otherwise.
        observation_bounds: our observation name -> (low, high) in SI units, where the
            FMU declares no min/max.
        output_factors: our output name -> factor to SI, for FMUs whose outputs declare
            no unit (e.g. ``{"rotational_speed": 2 * math.pi / 60}`` for rpm); applied in
            the reward and by `decode_observation` (observations and ``info["outputs"]``
            stay as the FMU gives them).
        observe_flow_error: append the flow's deviation from its target to the observation.
        observe_flow_target_time: append the time the flow has been at its target in a row,
            over ``t_done`` (the FMU's ``flow_target_time`` and ``t_done``).
        internal_step: the FMU's integration substep in s (its ``internal_step``, 0.01 by
            default): finer costs more, as a real export with a fine solver step does (1e-4
            makes a step about a millisecond; the worker benchmarks use it).
        normalize_obs, step_size: see `FMUEnv`.
    """

    def __init__(
        self,
        fmu: str | None = None,
        *,
        action_space: str = "discrete",
        w1: float = W1_ENERGY,
        w2: float = W2_OPPORTUNITY,
        w3: float = W3_AIR,
        w4: float = W4_BALL_VALVE,
        w5: float = W5_AIR_VALVE,
        w6: float = W6_GUIDE_VANES,
        w7: float = W7_FLOW_IN_BAND,
        w8: float = W8_FLOW_OFF_TARGET,
        w9: float = W9_TIMEOUT,
        target_flow_rate: float = 0.090,
        flow_band: float = 0.001,
        air_volume_max: float = AIR_VOLUME_MAX,
        air_volume_penalty: float = AIR_VOLUME_PENALTY,
        shutdown_penalty: float = SHUTDOWN_PENALTY,
        max_time: float = 150.0,
        parameters: Mapping[str, ParameterValue] | None = None,
        disturbances: Mapping[str, ParameterValue] | None = None,
        variable_names: Mapping[str, str] | None = None,
        observation_bounds: Mapping[str, tuple[float, float]] | None = None,
        output_factors: Mapping[str, float] | None = None,
        normalize_obs: bool = True,
        step_size: float = 0.2,
        observe_flow_error: bool = False,
        observe_flow_target_time: bool = False,
        internal_step: float | None = None,
    ):
        names = dict(variable_names or {})
        if internal_step is not None:  # a parameter of its own: --env-kwargs takes no dicts
            parameters = {**(parameters or {}), "internal_step": internal_step}

        def fmu_name(ours: str) -> str:
            return names.get(ours, ours)

        bounds = dict(observation_bounds or {})
        # the observed time spans the whole episode, whatever max_time is
        bounds.setdefault("simulation_time", (0.0, max_time))
        observations = [Observation(fmu_name(n), *bounds.get(n, (None, None))) for n in OBSERVATIONS]
        inputs = [fmu_name(n) for n in ACTION_INPUTS]
        if action_space == "discrete":
            actions = DiscreteActions(inputs, JOINT_ACTION_TABLE)
        elif action_space == "multi_discrete":
            actions = MultiDiscreteActions(inputs, ACTION_CHOICES)
        else:
            raise ValueError(f"action_space must be 'discrete' or 'multi_discrete', got {action_space!r}")
        if fmu is None:
            # imported here: `python -m envs.build` imports this package first
            from envs.build import fmu_path

            fmu = fmu_path("PumpStartUp")
        n_steps = whole_steps(max_time, step_size)
        super().__init__(
            fmu,
            observations=observations,
            actions=actions,
            step_size=step_size,
            parameters={fmu_name(k): v for k, v in (parameters or {}).items()},
            normalize_obs=normalize_obs,
            disturbances={fmu_name(k): v for k, v in (disturbances or {}).items()},
        )
        self.episode_steps = n_steps
        self.joint_actions = action_space == "discrete"
        self.w1, self.w2, self.w3, self.w4, self.w5 = w1, w2, w3, w4, w5
        self.w6, self.w7, self.w8, self.w9 = w6, w7, w8, w9
        self.target_flow_rate, self.flow_band = target_flow_rate, flow_band
        self.air_volume_max, self.air_volume_penalty = air_volume_max, air_volume_penalty
        self.shutdown_penalty, self.max_time = shutdown_penalty, max_time
        # by our name, for every output the task reads: the FMU's name and the factor to SI units
        task_names = dict.fromkeys(OBSERVATIONS + TaskOutputs._fields)
        factors = dict(output_factors or {})
        unknown = set(factors) - set(task_names)
        if unknown:
            raise ValueError(f"output_factors: {sorted(unknown)} are not outputs the task reads")
        self._fmu_names = {ours: fmu_name(ours) for ours in task_names}
        self._factors = {ours: float(factors.get(ours, 1.0)) for ours in task_names}
        self._get_task_outputs = operator.itemgetter(*(self._fmu_names[n] for n in TaskOutputs._fields))
        unit_factors = [self._factors[n] for n in TaskOutputs._fields]
        self._unit_factors = unit_factors if any(f != 1.0 for f in unit_factors) else None
        for ours in TaskOutputs._fields:
            self._variable(self._fmu_names[ours], "output")
        self._air_volume_exceeded = False
        self.observe_flow_error = observe_flow_error
        if observe_flow_error:
            self._flow_value = int(self._obs_index[OBSERVATIONS.index("flow_rate")])
            self._flow_error_span = FLOW_ERROR_SPAN * target_flow_rate
            self._append_to_observation_space(-self._flow_error_span, self._flow_error_span)
        self.observe_flow_target_time = observe_flow_target_time
        if observe_flow_target_time:
            timer, self._done_hold = fmu_name("flow_target_time"), self._hold_time(fmu_name("t_done"))
            self._variable(timer, "observe_flow_target_time: the output")
            if timer not in self.output_names:
                raise FMUEnvError(f"observe_flow_target_time: {timer!r} is not an output of the FMU")
            self._timer_value = self._read_names.index(timer)
            self._append_to_observation_space(0.0, self._done_hold)
        self.reward_range = self._per_step_reward_bounds()
        self.return_range = self._episode_return_bounds()

    # ------------------------------------------------------------------ helpers for users

    def command(self, air_valve: int, guide_vanes: int, speed_switch: int, ball_valve: int):
        """The action of this environment's action space for one command."""
        if self.joint_actions:
            return encode_action(air_valve, guide_vanes, speed_switch, ball_valve)
        encode_action(air_valve, guide_vanes, speed_switch, ball_valve)  # validates
        return np.array([air_valve, guide_vanes + 1, speed_switch, ball_valve], dtype=np.int64)

    def decode_observation(self, obs: Sequence[float]) -> dict[str, float]:
        """An observation in SI units (the speed in rad/s) by the names of `OBSERVATIONS`,
        whatever the FMU calls them (``variable_names``, ``output_factors`` applied)."""
        x = np.asarray(obs, dtype=float)[: len(OBSERVATIONS)]  # the flow error, if observed, is not a state
        if self.normalize_obs:
            x = self._obs_low + x * (self._obs_high - self._obs_low)
        return {ours: value * self._factors[ours] for ours, value in zip(OBSERVATIONS, x.tolist())}

    def task_outputs(self, outputs: Mapping[str, float]) -> dict[str, float]:
        """``info["outputs"]`` by the names of `OBSERVATIONS` and the outputs the reward
        reads, in SI units (``variable_names`` and ``output_factors`` applied)."""
        return {ours: outputs[fmu] * self._factors[ours] for ours, fmu in self._fmu_names.items() if fmu in outputs}

    def _per_step_reward_bounds(self) -> tuple[float, float]:
        """Bounds of one step's reward, term by term, over the observed ranges."""
        dt = self.step_size
        (q_lo, q_hi), (h_lo, h_hi) = (self._range("flow_rate"), self._range("head"))
        q_max, h_max = max(abs(q_lo), abs(q_hi)), max(abs(h_lo), abs(h_hi))
        flow = [dt * self.w7 * self.flow_band, 0.0, -dt * self.w8 * q_max * h_max]
        power = self._range("torque")[1] * self._range("rotational_speed")[1]
        terms = [
            (min(flow), max(flow)),
            sorted((-dt * self.w1 * power, 0.0)),
            (-dt * self.w2, -dt * self.w2),
            sorted((-dt * self.w3 * self._range("air_mass_flow")[1], 0.0)),
            sorted((-self.w4, 0.0)),
            sorted((-self.w5, 0.0)),
            sorted((-self.w6, 0.0)),
            sorted((-self.air_volume_penalty, 0.0)),
            sorted((-self.shutdown_penalty, 0.0)),
            sorted((-self.max_time * self.w9, 0.0)),
        ]
        return sum(t[0] for t in terms), sum(t[1] for t in terms)

    def _episode_return_bounds(self) -> tuple[float, float] | None:
        """Bounds of an episode's return, for algorithms that size a support (C51): the
        one-time penalties come at most once, not once per step as `reward_range`'s
        bound has them. With no positive reward the discounted return, for any
        discount, lies between the undiscounted worst case and 0."""
        if self.reward_range[1] > 0:
            return None
        one_time = self.air_volume_penalty + self.shutdown_penalty + self.max_time * self.w9
        recurring_low = self.reward_range[0] + one_time
        return recurring_low * self.episode_steps - one_time, 0.0

    def _append_to_observation_space(self, low: float, high: float) -> None:
        """One more observation after those the space has, in [low, high] ([0, 1] normalized)."""
        space = self.observation_space
        if self.normalize_obs:
            self.observation_space = gym.spaces.Box(0.0, 1.0, (space.shape[0] + 1,), np.float32)
        else:
            self.observation_space = gym.spaces.Box(
                np.append(space.low, low).astype(np.float32), np.append(space.high, high).astype(np.float32)
            )

    def _hold_time(self, name: str) -> float:
        """The seconds at the target flow that end the start-up: the FMU parameter `name` as set at reset
        (the upper bound where it is drawn), else its start value."""
        value = self.parameters.get(name)
        if value is None:
            value = self._variable(name, "observe_flow_target_time: the parameter").start
        value = getattr(value, "high", value)
        if value is None or not float(value) > 0:
            raise FMUEnvError(f"observe_flow_target_time: {name!r} must be a positive time, got {value!r}")
        return float(value)

    def _range(self, ours: str) -> tuple[float, float]:
        """The declared range of an output the reward reads, in SI units."""
        name = self._fmu_names[ours]
        if name in self.observation_names:
            i = self.observation_names.index(name)
            low, high = float(self._obs_low[i]), float(self._obs_high[i])
        else:
            low, high = self._bounds(Observation(name))
        factor = self._factors[ours]
        return tuple(sorted((low * factor, high * factor)))

    # ------------------------------------------------------------------ the task

    def reset(self, *, seed=None, options=None):
        self._air_volume_exceeded = False
        return super().reset(seed=seed, options=options)

    def _observe(self, values):
        obs = super()._observe(values)
        extra = []
        if self.observe_flow_error:
            error = values[self._flow_value] * self._factors["flow_rate"] - self.target_flow_rate
            error = min(max(error, -self._flow_error_span), self._flow_error_span)
            extra.append(0.5 + 0.5 * error / self._flow_error_span if self.normalize_obs else error)
        if self.observe_flow_target_time:
            held = min(max(float(values[self._timer_value]), 0.0), self._done_hold)
            extra.append(held / self._done_hold if self.normalize_obs else held)
        return np.append(obs, np.array(extra, np.float32)) if extra else obs

    def task_state(self):
        return self._air_volume_exceeded

    def restore_task_state(self, state):
        self._air_volume_exceeded = state

    def _task_outputs(self, outputs: Mapping[str, float]) -> TaskOutputs:
        values = self._get_task_outputs(outputs)
        if self._unit_factors is not None:
            values = [v * f for v, f in zip(values, self._unit_factors)]
        return TaskOutputs._make(values)

    def _ended_by_the_plant(self, outputs: Mapping[str, float]) -> bool:
        """Done, or tripped by the level switch min or the maximum pressure (flags, read as given)."""
        n = self._fmu_names
        return outputs[n["episode_done"]] >= 0.5 or outputs[n["level_switch_min"]] >= 0.5 or outputs[n["max_pressure"]] >= 0.5

    def step_reward(self, outputs, action):
        o = self._task_outputs(outputs)
        dt = self.step_size
        deviation = abs(self.target_flow_rate - o.flow_rate)
        if deviation <= self.flow_band:
            flow_rate_reward = self.w7 * deviation
        else:
            flow_rate_reward = -self.w8 * abs(o.flow_rate) * o.head
        power = 0.0 if o.synced >= 0.5 else o.torque * o.rotational_speed
        air_volume = 0.0
        if not self._air_volume_exceeded and o.air_mass_total > self.air_volume_max:
            self._air_volume_exceeded = True
            air_volume = -self.air_volume_penalty
        # step_reward runs after the step is counted: this is the last step if it reaches max_time
        timed_out = self._elapsed_steps >= self.episode_steps and not self._ended_by_the_plant(outputs)
        terms = {
            "flow_rate": dt * flow_rate_reward,
            "energy": -dt * self.w1 * power,
            "opportunity": -dt * self.w2,
            "air": -dt * self.w3 * o.air_mass_flow,
            "ball_valve_switch": -self.w4 if o.ball_valve_switch >= 0.5 else 0.0,
            "air_valve_switch": -self.w5 if o.air_valve_switch >= 0.5 else 0.0,
            "guide_vane_action": -self.w6 if o.guide_vane_action >= 0.5 else 0.0,
            "air_volume": air_volume,
            "shutdown": -self.shutdown_penalty if o.level_switch_min >= 0.5 or o.max_pressure >= 0.5 else 0.0,
            "timeout": -self.max_time * self.w9 if timed_out else 0.0,
        }
        return sum(terms.values()), terms

    def is_terminated(self, outputs):
        return self._elapsed_steps >= self.episode_steps or self._ended_by_the_plant(outputs)

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        if info.get("reward_terms", {}).get("timeout"):
            info["timeout"] = True
        if "outputs" in info:  # SB3's key for a goal reached: the start-up done
            info["is_success"] = info["outputs"][self._fmu_names["episode_done"]] >= 0.5
        return obs, reward, terminated, truncated, info

    def expert_policy(self, **settings) -> "ExpertPolicy":
        """The manual expert sequence as a policy over this environment's observations
        (`ExpertPolicy`; ``settings`` are its fields)."""
        return ExpertPolicy(self, **settings)


@dataclass
class ExpertPolicy:
    """The manual expert start-up sequence over the observation (the baseline every learnt
    policy is compared with; ``scripts/expert_baseline.py`` plays it). Call `reset` at the
    start of an episode, then ``policy(obs)`` gives the action of each step:

    1. open the air valve at the start; close it for good once ``air_budget`` kg of air
       are blown in
    2. turn the speed switch on once the level switch max closes (runner blown out)
    3. once synchronized and re-watered (level switch max open again for
       ``rewater_wait`` s), open the ball valve
    4. once the ball valve is fully open, open the guide vanes a step while the flow is
       more than ``flow_margin`` below the target (close them while it is that much above)
    """

    env: PumpStartUpEnv
    air_budget: float = 0.036
    rewater_wait: float = 2.5
    flow_margin: float = 0.0015
    air_open: bool = field(default=True, init=False)
    speed_on: bool = field(default=False, init=False)
    rewatered_since: float | None = field(default=None, init=False)
    ball_open: bool = field(default=False, init=False)

    def reset(self) -> None:
        self.air_open, self.speed_on, self.rewatered_since, self.ball_open = True, False, None, False

    def __call__(self, obs):
        o = self.env.decode_observation(obs)
        t = o["simulation_time"]
        if o["air_mass_total"] >= self.air_budget:
            self.air_open = False
        if o["level_switch_max"] >= 0.5:
            self.speed_on = True
        if o["synced"] >= 0.5 and o["level_switch_max"] < 0.5:
            if self.rewatered_since is None:
                self.rewatered_since = t
            if t - self.rewatered_since >= self.rewater_wait - 1e-9:
                self.ball_open = True
        guide_vanes = 0
        if o["ball_valve_position"] >= 1.0 - 1e-6:
            target = self.env.target_flow_rate
            if o["flow_rate"] < target - self.flow_margin:
                guide_vanes = 1
            elif o["flow_rate"] > target + self.flow_margin:
                guide_vanes = -1
        return self.env.command(int(self.air_open), guide_vanes, int(self.speed_on), int(self.ball_open))
