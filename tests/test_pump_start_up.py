"""PumpStartUp FMU, PumpStartUp-v0 / PumpStartUpStochastic-v0 and the expert baseline: the
acceptance behaviours of envs/fmus/PumpStartUp/readme.md on the real compiled FMU, the thesis
reward term by term and the ordering of returns it must give, the action encoding, the
Gymnasium contract, and the FMU's own contract (validation, state, robustness)."""

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import fmpy
import gymnasium as gym
import numpy as np
import pytest
from fmpy.validation import validate_fmu
from gymnasium.utils.env_checker import check_env

import envs  # noqa: F401
import pump_start_up_reference as reference
from conftest import load_script
from envs.pump_start_up import (
    ACTION_INPUTS,
    JOINT_ACTION_TABLE,
    N_JOINT_ACTIONS,
    NOISY_DISTURBANCES,
    OBSERVATIONS,
    STOCHASTIC_PARAMETERS,
    PumpStartUpEnv,
    decode_action,
    encode_action,
)

MODEL_DIR = Path(__file__).parent.parent / "envs" / "fmus" / "PumpStartUp"
RPM = 2 * math.pi / 60  # rad/s per rpm: info["outputs"] is SI
OMEGA_S = 1500 * RPM

expert_baseline = load_script("scripts/expert_baseline.py")


@pytest.fixture(scope="module")
def fmu():
    from envs.build import fmu_path

    return fmu_path("PumpStartUp")


def rollout(policy, env_id="PumpStartUp-v0", seed=0, **kwargs):
    """Run one episode; ``policy(outputs, t)`` gives (air, gv, speed, ball) from the last
    step's outputs (SI) and the time. Returns the per-step outputs, rewards, terms and ends."""
    env = gym.make(env_id, **kwargs)
    _, info = env.reset(seed=seed)
    out, trace = info["outputs"], {"outputs": [], "reward": [], "terms": [], "success": []}
    terminated = truncated = False
    while not (terminated or truncated):
        command = policy(out, out["simulation_time"])
        _, reward, terminated, truncated, info = env.step(env.unwrapped.command(*command))
        out = info["outputs"]
        trace["outputs"].append(out)
        trace["reward"].append(reward)
        trace["terms"].append(info["reward_terms"])
        trace["success"].append(info["is_success"])
    env.close()
    trace.update(terminated=terminated, truncated=truncated, ret=float(np.sum(trace["reward"])))
    return trace


def expert_episode(env_id="PumpStartUp-v0", seed=0, env_kwargs=None, **rules):
    env = gym.make(env_id, **(env_kwargs or {}))
    policy = expert_baseline.ExpertPolicy(env.unwrapped, **rules)
    episode = expert_baseline.run_episode(env, policy, seed=seed)
    env.close()
    return episode


def first_time(trace, name, value=1.0):
    for out in trace["outputs"]:
        if out[name] == value:
            return out["simulation_time"]
    return None


class ExpertCommands:
    """The expert sequence of envs/fmus/PumpStartUp/readme.md as fixed rules on the
    outputs, with hooks to deviate from it (the failure scenarios)."""

    def __init__(
        self, gv_before_bv=False, close_bv_at=None, air_always=False, blow=True, speed_at_start=False, ball_valve_delay=0.0
    ):
        self.gv_before_bv, self.close_bv_at = gv_before_bv, close_bv_at
        self.air_always, self.blow, self.speed_at_start = air_always, blow, speed_at_start
        self.ball_valve_delay = ball_valve_delay
        self.speed = speed_at_start
        self.rewatered = None

    def __call__(self, out, t):
        air = int(self.blow and (self.air_always or out["air_mass_total"] < 0.036))
        if out["level_switch_max"] or not self.blow:
            self.speed = True
        if out["synced"] and not out["level_switch_max"] and self.rewatered is None:
            self.rewatered = t
        ready = self.rewatered is not None and t - self.rewatered >= 2.5 + self.ball_valve_delay - 1e-9
        ball = int(ready and not self.gv_before_bv)
        if self.close_bv_at is not None and t >= self.close_bv_at:
            ball = 0
        gv = 0
        if (self.gv_before_bv and ready) or out["ball_valve_position"] >= 1.0:
            gv = 1 if out["flow_rate"] < 0.0885 and (self.gv_before_bv or out["synced"]) else 0
        return air, gv, int(self.speed), ball


# ---------------------------------------------------------------------------- the FMU


def test_fmu_validates_and_runs_in_fmpy(fmu):
    assert validate_fmu(str(fmu)) == []
    result = fmpy.simulate_fmu(str(fmu))  # the default experiment: 150 s, inputs at rest
    assert result["time"][-1] == pytest.approx(150.0)
    assert np.all(np.isfinite(result["head"]))
    assert result["rotational_speed"][-1] == 0 and result["head"][-1] == 27.5


def test_model_description_matches_config_and_documents_every_variable():
    # the air cushion's rows are the list both models include from common/, in its place
    shared = (MODEL_DIR.parent / "common" / "air_cushion_variables.h").read_text().split("#define AIR_CUSHION_VARIABLES(X)")[1]
    config = (MODEL_DIR / "config.h").read_text().replace("    AIR_CUSHION_VARIABLES(X)", shared)
    entries = re.findall(r'X\((VR_\w+), "([^"]+)", (KIND_\w+), ([^)]+)\)', config)
    root = ET.parse(MODEL_DIR / "modelDescription.xml").getroot()
    variables = root.findall("ModelVariables/ScalarVariable")
    assert [v.get("name") for v in variables] == [e[1] for e in entries]
    causality = {
        "KIND_INDEPENDENT": {"independent"},
        "KIND_INPUT": {"input"},
        "KIND_OUTPUT": {"output", "calculatedParameter"},
        "KIND_PARAMETER_FIXED": {"parameter"},
        "KIND_PARAMETER_TUNABLE": {"parameter"},
    }
    for position, (variable, (_, name, kind, start)) in enumerate(zip(variables, entries)):
        assert int(variable.get("valueReference")) == position, name
        assert variable.get("causality") in causality[kind], name
        assert variable.get("description"), name
        real = variable.find("Real")
        if kind.startswith("KIND_PARAMETER"):
            assert variable.get("variability") == ("fixed" if kind.endswith("FIXED") else "tunable")
            assert float(real.get("start")) == float(start), name
        if variable.get("causality") == "output":
            assert real.get("min") is not None and real.get("max") is not None, name
    # the units the wrapper converts: rpm to rad/s
    units = {u.get("name"): u.find("BaseUnit").attrib for u in root.findall("UnitDefinitions/Unit")}
    assert float(units["rpm"]["factor"]) == pytest.approx(RPM)
    sources = {f.get("name") for f in root.findall("CoSimulation/SourceFiles/File")}
    assert {"model.c", "air_cushion.c", "fmi2_cosimulation.c"} <= sources


def test_model_matches_an_independent_scipy_integration_of_its_equations():
    """Two event-free stretches of a start-up against Radau: blow-out and spin-up (level,
    air, speed) and the guide vanes opening onto the primed runner (flow)."""
    commands = []
    for k in range(750):
        commands.append((int(k < 150), int(290 <= k < 345), int(k >= 50), int(k >= 230)))
    trace = rollout(lambda out, t: commands[round(t / 0.2)])
    outputs = trace["outputs"]
    times = [0.2 * (i + 1) for i in range(190)]  # to 38 s: before the synchronization latch
    x = reference.BlowOutSpinUp(t_on=10.0, t_air_close=30.0).solve(38.0, times)
    level = np.array([o["water_level"] for o in outputs[:190]])
    speed = np.array([o["rotational_speed"] for o in outputs[:190]])
    air = np.array([o["air_mass_total"] for o in outputs[:190]])
    assert np.max(np.abs(level - x[:, 0])) < 1e-5 * 0.5
    assert np.max(np.abs(speed - x[:, 3])) < 1e-5 * OMEGA_S
    assert np.max(np.abs(air - x[:, 2])) < 1e-5 * x[-1, 2]

    start = outputs[290]  # after the first guide vane step (58.2 s): synced, primed, valve open
    assert start["synced"] == 1 and start["runner_fill"] == 1 and start["ball_valve_position"] == 1
    q = reference.guide_vane_opening_flow(
        start["guide_vane_opening"], start["flow_rate"], 10.8, [0.2 * (i + 1) for i in range(99)]
    )
    flow = np.array([o["flow_rate"] for o in outputs[291:390]])
    assert np.max(np.abs(flow - q)) < 1e-4 * 0.09


def test_snapshots_reset_and_fmi3_reproduce_the_episode():
    actions = [encode_action(*c) for c in [(1, 0, 1, 0)] * 60 + [(0, 1, 1, 1)] * 40]
    env = gym.make("PumpStartUp-v0").unwrapped
    env.reset(seed=0)
    for a in actions[:50]:
        env.step(a)
    snapshot = env.save_state()
    first = [env.step(a)[1] for a in actions[50:]]
    env.restore_state(snapshot)
    assert [env.step(a)[1] for a in actions[50:]] == first
    env.reset(seed=0)
    again = [env.step(a)[1] for a in actions]
    assert again[50:] == first
    env.close()

    from envs.build import fmu_path

    env3 = PumpStartUpEnv(fmu=fmu_path("PumpStartUp", fmi_version=3))
    env3.reset(seed=0)
    assert [env3.step(a)[1] for a in actions] == again
    env3.close()


def test_random_actions_never_give_nan_or_leave_the_declared_ranges():
    env = gym.make("PumpStartUp-v0", normalize_obs=False).unwrapped
    env.action_space.seed(1)
    low, high = env._obs_low, env._obs_high
    for episode in range(12):
        rng = np.random.default_rng(episode)
        change = 1.0 if episode % 3 == 0 else 0.05  # sticky commands get the unit somewhere
        env.reset(seed=episode)
        action = env.action_space.sample()
        for _ in range(750):
            if rng.random() < change:
                action = env.action_space.sample()
            _, reward, terminated, truncated, info = env.step(action)
            values = np.array([info["outputs"][n] for n in OBSERVATIONS])
            assert "fmu_error" not in info and np.all(np.isfinite(values)) and np.isfinite(reward)
            assert np.all(values >= low - 1e-9) and np.all(values <= high + 1e-9), info["outputs"]
            if terminated or truncated:
                break
    env.close()


def test_closing_the_ball_valve_under_flow_stays_finite_even_with_coarse_substeps():
    for internal_step in (0.01, 0.2):
        trace = rollout(ExpertCommands(close_bv_at=75.0), parameters={"internal_step": internal_step})
        last = trace["outputs"][-1]
        assert last["max_pressure"] == 1 and trace["terminated"], internal_step
        assert all(np.isfinite(o["flow_rate"]) and abs(o["flow_rate"]) < 0.2 for o in trace["outputs"])


def test_a_step_the_model_cannot_take_is_discarded_with_a_message(fmu):
    # one step of 1000 s in substeps of 1 us: 10^9 of them, more than a step may take
    env = PumpStartUpEnv(fmu=fmu, step_size=1000.0, max_time=1000.0, parameters={"internal_step": 1e-6})
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(0)
    assert terminated and info["fmu_status"] == "discard"
    assert "substeps" in info["fmu_message"]
    assert info["outputs"]["simulation_time"] == 0.0  # left at the last communication point
    env.reset(seed=0)  # and the environment starts over
    env.close()


def test_an_internal_step_too_long_for_the_explicit_part_is_refused(fmu):
    env = PumpStartUpEnv(fmu=fmu, parameters={"internal_step": 0.5})
    with pytest.raises(envs.FMUEnvError, match="internal_step must lie in"):
        env.reset(seed=0)
    env.close()


def test_invalid_parameters_are_refused_with_a_message(fmu):
    env = PumpStartUpEnv(fmu=fmu, parameters={"T_bv": -1.0})
    with pytest.raises(envs.FMUEnvError, match="T_bv must be positive"):
        env.reset(seed=0)
    env.close()


# ---------------------------------------------------------------------------- acceptance


def test_expert_sequence_starts_the_unit_in_about_82_seconds():
    trace = rollout(ExpertCommands())
    last = trace["outputs"][-1]
    assert trace["terminated"] and last["episode_done"] == 1
    assert last["simulation_time"] == pytest.approx(82.0, abs=1.5)
    assert last["max_pressure"] == 0 and last["level_switch_min"] == 0
    assert not any(o["level_switch_min"] or o["max_pressure"] for o in trace["outputs"])
    assert last["rotational_speed"] == pytest.approx(OMEGA_S)
    assert last["flow_rate"] == pytest.approx(0.090, rel=0.02)
    assert last["head"] == pytest.approx(29.0, abs=0.5)
    assert last["torque"] == pytest.approx(194.0, rel=0.02)
    assert last["air_mass_total"] == pytest.approx(0.036, rel=0.05)
    assert last["guide_vane_opening"] == pytest.approx(0.55 * 0.020, rel=0.05)
    # the milestones of envs/fmus/PumpStartUp/readme.md
    assert first_time(trace, "level_switch_max") == pytest.approx(10.0, abs=1.0)
    assert first_time(trace, "synced") == pytest.approx(41.0, abs=1.0)
    assert first_time(trace, "runner_fill") == pytest.approx(47.0, abs=2.0)
    assert first_time(trace, "ball_valve_position") == pytest.approx(57.0, abs=1.5)
    speed_at_40 = trace["outputs"][199]["rotational_speed"]
    assert speed_at_40 == pytest.approx(OMEGA_S, rel=0.005)


def test_the_disturbance_inputs_act_on_the_plant():
    """At their start values nothing changes; no valve flow, no blow-out; no converter torque,
    no speed; a higher headwater, a higher head at the end."""
    nominal = rollout(ExpertCommands())
    at_start_values = rollout(
        ExpertCommands(), disturbances={"valve_flow_share": 1.0, "headwater_wave": 0.0, "converter_torque_share": 1.0}
    )
    assert at_start_values["outputs"] == nominal["outputs"] and at_start_values["ret"] == nominal["ret"]
    without_air = rollout(ExpertCommands(), disturbances={"valve_flow_share": 0.0})
    assert max(o["air_mass_total"] for o in without_air["outputs"]) == 0.0
    assert not any(o["level_switch_max"] for o in without_air["outputs"])
    without_torque = rollout(ExpertCommands(), disturbances={"converter_torque_share": 0.0})
    assert max(o["rotational_speed"] for o in without_torque["outputs"]) < 0.01 * OMEGA_S
    higher = rollout(ExpertCommands(), disturbances={"headwater_wave": 1.0})
    assert higher["outputs"][-1]["head"] > nominal["outputs"][-1]["head"] + 0.5


def test_noisy_variant_disturbs_every_step_reproducibly():
    runs = [expert_episode("PumpStartUpNoisy-v0", seed=s) for s in (1, 2, 1)]
    assert runs[0].rows == runs[2].rows and runs[0].episode_return != runs[1].episode_return  # the seed fixes every draw
    assert runs[0].episode_return != expert_episode().episode_return
    env = gym.make("PumpStartUpNoisy-v0")
    env.reset(seed=0)
    draws = [env.step(0)[4]["disturbances"] for _ in range(200)]
    env.close()
    waves = [d["headwater_wave"] for d in draws]
    assert len(set(waves)) == 200 and -0.5 <= min(waves) and max(waves) <= 0.5
    flows = np.array([d["valve_flow_share"] for d in draws])
    assert 0 < (flows == 0).sum() < 100 and np.all((flows[flows > 0] >= 0.5) & (flows[flows > 0] <= 1.5))
    torque = np.array([d["converter_torque_share"] for d in draws])
    assert set(torque) == {0.5, 1.0} and 0 < (torque == 0.5).sum() < 80
    assert set(NOISY_DISTURBANCES) == {"valve_flow_share", "headwater_wave", "converter_torque_share"}


def test_without_blow_out_the_converter_stalls_near_1310_rpm_and_never_syncs():
    trace = rollout(ExpertCommands(blow=False))
    speeds = np.array([o["rotational_speed"] for o in trace["outputs"]]) / RPM
    assert trace["terminated"] and trace["outputs"][-1]["simulation_time"] == pytest.approx(150.0)  # the timeout
    assert speeds.max() == pytest.approx(1310, rel=0.02)
    assert speeds[-50:].std() < 1.0  # it stays there
    assert not any(o["synced"] for o in trace["outputs"])
    assert trace["outputs"][-1]["motor_torque"] == pytest.approx(60.0)  # at the SFC's limit


def test_guide_vanes_opened_before_the_ball_valve_trip_the_max_pressure():
    trace = rollout(ExpertCommands(gv_before_bv=True))
    last = trace["outputs"][-1]
    assert trace["terminated"] and last["max_pressure"] == 1 and last["episode_done"] == 0
    assert last["ball_valve_position"] == 0 and last["guide_vane_opening"] > 0
    heads = [o["head"] for o in trace["outputs"]]
    assert max(heads) > 36.0
    # the head stays above the trip level for 2 s before the trip, not less
    above = [o["head"] > 36.0 for o in trace["outputs"]]
    assert sum(above[-11:]) >= 10


def test_the_short_spike_when_opening_the_vanes_onto_a_primed_runner_does_not_trip():
    trace = rollout(ExpertCommands())
    gv_start = next(i for i, o in enumerate(trace["outputs"]) if o["guide_vane_opening"] > 0)
    assert not any(o["max_pressure"] for o in trace["outputs"][gv_start:])


def test_closing_the_ball_valve_under_flow_trips():
    trace = rollout(ExpertCommands(close_bv_at=75.0))
    last = trace["outputs"][-1]
    assert trace["terminated"] and last["max_pressure"] == 1 and last["episode_done"] == 0
    assert 75.0 < last["simulation_time"] < 75.0 + 12.0
    assert last["ball_valve_position"] < 0.5
    assert trace["terms"][-1]["shutdown"] == pytest.approx(-300.0)


def test_too_much_air_hits_the_level_switch_min():
    trace = rollout(ExpertCommands(air_always=True))
    last = trace["outputs"][-1]
    assert trace["terminated"] and last["level_switch_min"] == 1 and last["max_pressure"] == 0
    assert last["simulation_time"] == pytest.approx(42.0, abs=3.0)
    terms = {k: sum(t[k] for t in trace["terms"]) for k in trace["terms"][0]}
    assert terms["shutdown"] == pytest.approx(-300.0)
    assert terms["air_volume"] == pytest.approx(-60.0)  # counted once


def test_reverse_flow_through_a_blown_out_runner_is_reported_and_floods_it():
    def policy(out, t):  # blown out at rest, then guide vanes and ball valve open
        return (int(t < 15.0), int(t >= 15.0), 0, int(t >= 15.0))

    trace = rollout(policy)
    reverse = [o for o in trace["outputs"] if o["reverse_flow"]]
    assert reverse and min(o["flow_rate"] for o in trace["outputs"]) < -0.05
    assert trace["outputs"][-1]["runner_fill"] == 1.0  # the cushion is gone


# ---------------------------------------------------------------------------- reward


def test_reward_terms_sum_to_the_reward_and_stay_in_the_reward_range():
    env = gym.make("PumpStartUp-v0")
    low, high = env.unwrapped.reward_range
    for scenario in (ExpertCommands(), ExpertCommands(air_always=True), ExpertCommands(blow=False)):
        trace = rollout(scenario)
        for reward, terms in zip(trace["reward"], trace["terms"]):
            assert reward == pytest.approx(sum(terms.values()), abs=1e-12)
            assert low <= reward <= high
        assert set(trace["terms"][0]) == {
            "flow_rate",
            "energy",
            "opportunity",
            "air",
            "ball_valve_switch",
            "air_valve_switch",
            "guide_vane_action",
            "air_volume",
            "shutdown",
            "timeout",
        }
    env.close()


def test_doing_nothing_times_out_with_the_timeout_penalty_on_the_last_step():
    trace = rollout(lambda out, t: (0, 0, 0, 0))
    # the end at max_time is a state of the MDP (the time is observed): terminated, not truncated
    assert trace["terminated"] and not trace["truncated"] and len(trace["reward"]) == 750
    assert [t["timeout"] for t in trace["terms"]].count(0.0) == 749
    assert trace["terms"][-1]["timeout"] == pytest.approx(-150.0)
    assert trace["ret"] == pytest.approx(-300.0)


def test_info_says_is_success_on_the_step_the_start_up_is_done_and_never_otherwise():
    done = rollout(ExpertCommands())
    assert done["success"][-1] and done["outputs"][-1]["episode_done"] == 1 and not any(done["success"][:-1])
    for failed in (rollout(lambda out, t: (0, 0, 0, 0)), rollout(ExpertCommands(close_bv_at=75.0))):  # time-out, trip
        assert failed["terminated"] and not any(failed["success"])


@pytest.mark.parametrize("step_size, max_time", [(0.1, 150.0), (0.2, 200.0), (0.5, 60.0), (1.0, 150.0)])
def test_any_step_size_and_max_time_end_where_they_say(step_size, max_time):
    env = gym.make("PumpStartUp-v0", step_size=step_size, max_time=max_time)
    assert env.spec.max_episode_steps is None  # one time limit, the environment's own
    obs, _ = env.reset(seed=0)
    time_index = OBSERVATIONS.index("simulation_time")
    nothing = env.unwrapped.command(0, 0, 0, 0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(nothing)
        steps += 1
    assert terminated and not truncated and info["timeout"]
    assert steps == round(max_time / step_size)
    assert info["outputs"]["simulation_time"] == pytest.approx(max_time)
    assert info["reward_terms"]["timeout"] == pytest.approx(-max_time)
    assert obs[time_index] == pytest.approx(1.0)  # the observed time spans [0, max_time]
    low, high = env.unwrapped.return_range
    assert low <= -2 * max_time <= high  # doing nothing: -1 a second and the timeout
    env.close()


@pytest.mark.parametrize("max_time", [150.1, 0.0, -10.0, float("nan")])
def test_a_max_time_of_no_whole_number_of_steps_is_refused(max_time):
    with pytest.raises(ValueError, match="positive whole number of steps of 0.2 s"):
        PumpStartUpEnv(max_time=max_time)


def test_the_return_range_bounds_the_returns_of_random_and_expert_policies():
    env = gym.make("PumpStartUpStochastic-v0")
    low, high = env.unwrapped.return_range
    expert = env.unwrapped.expert_policy()
    rng = np.random.default_rng(0)
    for episode in range(4):
        obs, _ = env.reset(seed=episode)
        expert.reset()
        total, done = 0.0, False
        while not done:
            action = expert(obs) if episode % 2 else int(rng.integers(24))
            obs, reward, terminated, truncated, _ = env.step(action)
            total, done = total + reward, terminated or truncated
        assert low <= total <= high
    env.close()


def test_the_returns_are_ordered_as_the_task_demands():
    expert = expert_episode()
    nothing = rollout(lambda out, t: (0, 0, 0, 0))["ret"]
    trips = {
        name: rollout(policy)
        for name, policy in {
            "guide vanes first": ExpertCommands(gv_before_bv=True),
            "ball valve closed under flow": ExpertCommands(close_bv_at=75.0),
            "too much air": ExpertCommands(air_always=True),
            "early trip": lambda out, t: (int(t < 12), int(out["synced"] == 1), 1, 0),
        }.items()
    }
    assert expert.done and expert.trip is None
    assert expert.episode_return > nothing + 100  # clearly above doing nothing
    for name, trace in trips.items():
        assert trace["terms"][-1]["shutdown"] < 0, name
        assert trace["ret"] < expert.episode_return - 100, name
        assert trace["ret"] < nothing, name  # a trip is worse than not starting at all
    # sooner at the target without a trip scores higher
    slower = [expert_episode(rewater_wait=2.5 + d) for d in (5.0, 10.0, 20.0)]
    assert all(e.done and e.trip is None for e in slower)
    returns = [expert.episode_return] + [e.episode_return for e in slower]
    times = [expert.time] + [e.time for e in slower]
    assert times == sorted(times) and returns == sorted(returns, reverse=True)
    faster = rollout(ExpertCommands(speed_at_start=True))  # converter on together with the air
    assert faster["terminated"] and faster["outputs"][-1]["episode_done"] == 1
    assert faster["outputs"][-1]["simulation_time"] < expert.time
    assert faster["ret"] > expert.episode_return


def test_reward_weights_are_keyword_arguments():
    base = rollout(ExpertCommands())
    doubled = rollout(ExpertCommands(), w2=2.0, w4=0.0)
    steps = len(base["reward"])
    assert len(doubled["reward"]) == steps
    expected = base["ret"] - 0.2 * steps + 10.0  # one ball valve operation, now free
    assert doubled["ret"] == pytest.approx(expected, abs=1e-9)


# ---------------------------------------------------------------------------- spaces, API


def test_joint_action_decoding_round_trips_and_reaches_the_fmu():
    seen = set()
    for k in range(N_JOINT_ACTIONS):
        command = decode_action(k)
        assert encode_action(*command) == k
        assert JOINT_ACTION_TABLE[k] == tuple(float(c) for c in command)
        seen.add(command)
    assert len(seen) == 24
    assert decode_action(encode_action(1, -1, 0, 1)) == (1, -1, 0, 1)
    with pytest.raises(ValueError):
        encode_action(0, 2, 0, 0)
    with pytest.raises(ValueError):
        decode_action(24)
    env = gym.make("PumpStartUp-v0").unwrapped
    assert env.action_space == gym.spaces.Discrete(24)
    env.reset(seed=0)
    for k in (0, 5, 13, 23):
        env.step(k)
        assert tuple(env._in_values) == JOINT_ACTION_TABLE[k]
    assert list(env.action_spec.inputs) == list(ACTION_INPUTS)
    env.close()


def test_the_multi_discrete_option_gives_the_same_episode():
    env = gym.make("PumpStartUp-v0", action_space="multi_discrete")
    assert env.action_space == gym.spaces.MultiDiscrete([2, 3, 2, 2])
    assert env.unwrapped.command(1, -1, 0, 1).tolist() == [1, 0, 0, 1]
    env.close()
    joint = expert_episode()
    multi = expert_episode(env_kwargs={"action_space": "multi_discrete"})
    assert multi.episode_return == joint.episode_return and multi.time == joint.time


def test_observations_are_the_19_table_states_normalized_with_flags_kept():
    env = gym.make("PumpStartUp-v0")
    assert env.observation_space == gym.spaces.Box(0, 1, (19,), np.float32)
    assert env.unwrapped.observation_names == list(OBSERVATIONS)
    obs, _ = env.reset(seed=0)
    policy = expert_baseline.ExpertPolicy(env.unwrapped)
    policy.reset()
    flags = [
        OBSERVATIONS.index(n)
        for n in (
            "synced",
            "flow_rate_target",
            "level_switch_max",
            "level_switch_min",
            "max_pressure",
            "air_valve_switch",
            "episode_done",
            "ball_valve_switch",
            "guide_vane_action",
        )
    ]
    terminated = False
    while not terminated:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        assert set(obs[flags].tolist()) <= {0.0, 1.0}
        decoded = env.unwrapped.decode_observation(obs)
        assert decoded["flow_rate"] == pytest.approx(info["outputs"]["flow_rate"], abs=1e-7)
    assert obs[OBSERVATIONS.index("rotational_speed")] == pytest.approx(1500 / 1650)
    assert obs[OBSERVATIONS.index("episode_done")] == 1.0
    env.close()


@pytest.mark.parametrize("action_space", ["discrete", "multi_discrete"])
def test_passes_gymnasiums_env_checker(action_space):
    env = gym.make("PumpStartUp-v0", action_space=action_space)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_registered_ids_and_time_limit():
    for env_id in ("PumpStartUp-v0", "PumpStartUpStochastic-v0"):
        env = gym.make(env_id)
        assert env.spec.max_episode_steps is None and env.unwrapped.episode_steps == 750
        assert env.unwrapped.step_size == 0.2 and env.unwrapped.max_time == 150.0
        assert all(np.isfinite(env.unwrapped.reward_range))
        env.close()


def test_the_stochastic_variant_draws_the_plant_at_reset_and_the_expert_still_starts_it():
    env = gym.make("PumpStartUpStochastic-v0")
    drawn = []
    for seed in (0, 1):
        _, info = env.reset(seed=seed)
        drawn.append(info["outputs"]["vessel_pressure"])
    assert drawn[0] != drawn[1]
    env.close()
    assert set(STOCHASTIC_PARAMETERS) <= {v.name for v in env.unwrapped.model_description.modelVariables}
    episodes = [expert_episode("PumpStartUpStochastic-v0", seed=s) for s in range(6)]
    assert all(e.done and e.trip is None for e in episodes)
    assert len({round(e.episode_return, 9) for e in episodes}) > 1  # not a Dirac
    again = expert_episode("PumpStartUpStochastic-v0", seed=3)
    assert again.episode_return == episodes[3].episode_return


def test_a_users_fmu_with_other_names_and_no_units_plugs_in(fmu, tmp_path):
    """Our FMU renamed the way an export might name it, with the speed in rpm and no unit
    definition: variable_names and output_factors give the same task."""
    import zipfile

    renamed = tmp_path / "Export.fmu"
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(renamed, "w") as target:
        for item in source.infolist():
            data = source.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                text = text.replace('name="rotational_speed"', 'name="Unit.Speed"')
                text = text.replace('name="flow_rate"', 'name="Pipe.Q"')
                text = text.replace('unit="rpm" min="0.0" max="1650.0"', 'min="0.0" max="1650.0"')
                data = text.encode()
            target.writestr(item, data)
    names = {"rotational_speed": "Unit.Speed", "flow_rate": "Pipe.Q"}
    episode = expert_episode(
        env_kwargs={"fmu": str(renamed), "variable_names": names, "output_factors": {"rotational_speed": RPM}}
    )
    assert episode.final["rotational_speed"] == pytest.approx(OMEGA_S)  # converted to SI
    assert episode.done and episode.episode_return == pytest.approx(expert_episode().episode_return, abs=1e-9)
    with pytest.raises(envs.FMUEnvError, match="no such variable"):
        PumpStartUpEnv(fmu=fmu, variable_names={"head": "Plant.Head"})


# ---------------------------------------------------------------------------- the baseline


def test_expert_baseline_script_reports_and_writes_the_trajectory(tmp_path, capsys):
    path = tmp_path / "expert.csv"
    (episode,) = expert_baseline.main(expert_baseline.Args(csv=str(path)))
    printed = capsys.readouterr().out
    assert "time to done" in printed and "air used" in printed and "trips: none" in printed
    assert episode.done and 80.0 <= episode.time <= 85.0 and episode.trip is None
    assert episode.episode_return == pytest.approx(-107.0, abs=2.0)
    assert episode.air_used == pytest.approx(0.036, rel=0.05)
    import csv

    with open(path) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == episode.steps
    assert set(OBSERVATIONS) <= set(rows[0])
    assert float(rows[-1]["rotational_speed"]) == pytest.approx(1500.0)  # rpm, as in Table 6.1
    assert sum(float(r["reward"]) for r in rows) == pytest.approx(episode.episode_return)


def test_expert_baseline_benchmark_runs(capsys):
    assert expert_baseline.main(expert_baseline.Args(benchmark=True, benchmark_episodes=1)) == []
    assert "us per env.step" in capsys.readouterr().out


@pytest.mark.parametrize("normalize_obs", [True, False])
def test_the_flow_error_observation_is_the_deviation_from_the_target(normalize_obs):
    env = gym.make("PumpStartUpStochastic-v0", observe_flow_error=True, normalize_obs=normalize_obs)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (len(OBSERVATIONS) + 1,)
    obs, _ = env.reset(seed=3)
    expert = env.unwrapped.expert_policy()  # reads the 19 states, whatever follows them
    expert.reset()
    errors, terminated = [], False
    while not terminated:
        obs, _, terminated, truncated, info = env.step(expert(obs))
        assert obs in env.observation_space and not truncated
        deviation = np.clip((info["outputs"]["flow_rate"] - 0.090) / 0.009, -1.0, 1.0)
        expected = 0.5 + 0.5 * deviation if normalize_obs else 0.009 * deviation
        errors.append((obs[-1], expected))
    assert info["outputs"]["episode_done"] == 1.0  # the expert still finishes
    np.testing.assert_allclose(*zip(*errors), atol=1e-6)
    assert errors[0][1] == (0.0 if normalize_obs else -0.009)  # no flow: 10 % or more below the target
    env.close()


@pytest.mark.parametrize("normalize_obs", [True, False])
def test_the_flow_target_time_observation_is_the_done_timer_over_t_done(normalize_obs):
    """After the flow error: the FMU's timer of the flow at its target in a row, over t_done (10 s here), which
    climbs while the flow holds and reaches 1 on the step that ends the start-up."""
    env = gym.make(
        "PumpStartUpNoisy-v0", observe_flow_error=True, observe_flow_target_time=True, normalize_obs=normalize_obs,
        parameters={"t_done": 10.0},
    )  # fmt: skip
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (len(OBSERVATIONS) + 2,)
    obs, _ = env.reset(seed=3)
    expert = env.unwrapped.expert_policy()
    expert.reset()
    held, terminated = [], False
    while not terminated:
        obs, _, terminated, truncated, info = env.step(expert(obs))
        assert obs in env.observation_space and not truncated
        expected = min(info["outputs"]["flow_target_time"], 10.0)
        held.append((obs[-1], expected / 10.0 if normalize_obs else expected))
    assert info["outputs"]["episode_done"] == 1.0
    np.testing.assert_allclose(*zip(*held), atol=1e-6)
    assert held[0][0] == 0.0 and held[-1][0] == (1.0 if normalize_obs else 10.0)
    assert 0 < sum(0 < h < held[-1][0] for h, _ in held)  # it climbs, not jumps
    env.close()


def test_observing_the_flow_target_time_of_an_fmu_without_the_timer_names_what_is_missing():
    with pytest.raises(envs.FMUEnvError, match="observe_flow_target_time: the output 'hold_timer': model .* has no such"):
        gym.make("PumpStartUp-v0", observe_flow_target_time=True, variable_names={"flow_target_time": "hold_timer"})
    with pytest.raises(envs.FMUEnvError, match="'t_done' must be a positive time, got 0.0"):
        gym.make("PumpStartUp-v0", observe_flow_target_time=True, parameters={"t_done": 0.0})
