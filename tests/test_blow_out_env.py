"""BlowOut-v0 and BlowOutStochastic-v0: the acceptance behaviours of envs/fmus/BlowOut/readme.md
read through the environment, the thesis reward, and the Gymnasium contract."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs  # noqa: F401
from envs.blow_out import NOISY_DISTURBANCES, STOCHASTIC_PARAMETERS
from envs.fmu_env import FMUEnvError


def run(actions, env_id="BlowOut-v0", seed=0, output_prefix="", **kwargs):
    env = gym.make(env_id, normalize_obs=False, **kwargs)
    obs, info = env.reset(seed=seed)
    trace = {"level": [], "air": [], "vessel": [], "reward": [], "terms": [], "obs": [obs]}
    truncated = False
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        assert not terminated
        out = {k.removeprefix(output_prefix): v for k, v in info["outputs"].items()}
        trace["level"].append(out["water_level_norm"])
        trace["air"].append(out["air_mass_total"])
        trace["vessel"].append(out["vessel_pressure"])
        trace["reward"].append(reward)
        trace["terms"].append(info["reward_terms"])
        trace["obs"].append(obs)
    env.close()
    trace = {k: np.array(v) if k != "terms" else v for k, v in trace.items()}
    trace["truncated"] = truncated
    return trace


def in_band(levels):
    return int(np.sum((levels >= 0.28) & (levels <= 0.79)))


def test_blow_for_40_seconds():
    t = run([1] * 40 + [0] * 80)
    level_at = {s: t["level"][s - 1] for s in (10, 20, 30, 40, 80, 120)}
    expected = {10: 0.78, 20: 0.59, 30: 0.43, 40: 0.295, 80: 0.55, 120: 0.784}
    for s, value in expected.items():
        assert level_at[s] == pytest.approx(value, rel=0.02), s
    assert t["level"].min() == pytest.approx(0.295, rel=0.02)
    assert np.argmin(t["level"]) == 39
    assert in_band(t["level"]) == 111
    assert t["air"][-1] == pytest.approx(0.0459, rel=0.02)
    assert t["vessel"][0] < 6.0e5 and t["vessel"][-1] == pytest.approx(4.1e5, rel=0.02)
    assert t["reward"].sum() == pytest.approx(97.4, abs=0.5)  # BlowOut readme.md: "about 97"
    assert t["truncated"]  # 120 steps end by truncation


def test_blow_for_45_seconds_drops_below_the_band():
    t = run([1] * 45 + [0] * 75)
    assert t["level"].min() < 0.28
    assert t["level"].min() == pytest.approx(0.27, abs=0.005)


def test_blowing_all_the_time_is_held_near_the_lip():
    t = run([1] * 120)
    first_below = int(np.argmax(t["level"] <= 0.28)) + 1
    assert first_below == pytest.approx(42, abs=2)
    assert np.all(np.abs(t["level"][50:] - 0.275) < 0.01)


def test_never_blowing_stays_full():
    t = run([0] * 120)
    assert np.all(t["level"] == 1.0)
    assert t["air"][-1] == 0.0


def test_reward_terms_follow_the_thesis_and_sum_to_the_reward():
    t = run([1, 1, 0, 0, 1] + [1] * 35 + [0] * 80)
    for reward, terms in zip(t["reward"], t["terms"]):
        assert sum(terms.values()) == pytest.approx(reward)
    assert t["terms"][0] == pytest.approx({"water_level": -0.5, "air": -0.2, "switch": -0.8}, abs=0.01)
    assert t["terms"][1]["switch"] == 0.0 and t["terms"][2]["switch"] == -0.8
    assert t["terms"][2]["air"] == 0.0


def test_reward_weights_are_keyword_arguments():
    a = run([1] * 40 + [0] * 80, w1=2.0, w2=0.0, w3=0.0)
    assert a["reward"].sum() == pytest.approx(2 * sum(t["water_level"] for t in run([1] * 40 + [0] * 80)["terms"]))


def test_observation_is_level_air_and_previous_action():
    raw = run([1, 1, 0])
    norm_env = gym.make("BlowOut-v0")
    obs, _ = norm_env.reset(seed=0)
    assert norm_env.observation_space == gym.spaces.Box(0, 1, (3,), np.float32)
    np.testing.assert_allclose(obs, [1.0, 0.0, 0.0])
    for a, si in zip([1, 1, 0], raw["obs"][1:]):
        obs, *_ = norm_env.step(a)
        np.testing.assert_allclose(obs, si / np.array([0.5, 0.25, 1.0]), rtol=1e-6)
        assert obs[2] == a
    norm_env.close()


@pytest.mark.parametrize("env_id", ["BlowOut-v0", "BlowOutStochastic-v0", "BlowOutNoisy-v0"])
def test_passes_the_gymnasium_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_stochastic_variant_draws_parameters_reproducibly():
    env = gym.make("BlowOutStochastic-v0", normalize_obs=False)
    first = [env.reset(seed=s)[0][0] for s in (1, 2, 1)]
    assert first[0] == first[2] and first[0] != first[1]
    starts = [env.reset()[0][0] for _ in range(200)]
    assert 0.0 <= min(starts) < 0.05 and 0.45 < max(starts) <= 0.5
    env.close()
    # the same action sequence gives different returns on different plants
    returns = {run([1] * 40 + [0] * 80, "BlowOutStochastic-v0", seed=s)["reward"].sum() for s in range(4)}
    assert len(returns) == 4
    assert set(STOCHASTIC_PARAMETERS) == {"k_leak", "C_valve", "p_vessel_0", "z_tw", "w_start"}


@pytest.mark.parametrize("normalize_obs", [True, False])
def test_observe_parameters_appends_exactly_the_drawn_plant(normalize_obs):
    hidden = gym.make("BlowOutStochastic-v0", normalize_obs=normalize_obs)
    observed = gym.make("BlowOutStochastic-v0", normalize_obs=normalize_obs, observe_parameters=True)
    assert observed.observation_space.shape == (3 + len(STOCHASTIC_PARAMETERS),)
    obs, info = observed.reset(seed=7)
    plain, plain_info = hidden.reset(seed=7)
    assert info["parameters"] == plain_info["parameters"] and set(info["parameters"]) == set(STOCHASTIC_PARAMETERS)
    drawn = np.array([info["parameters"][name] for name in STOCHASTIC_PARAMETERS])
    low = np.array([u.low for u in STOCHASTIC_PARAMETERS.values()])
    high = np.array([u.high for u in STOCHASTIC_PARAMETERS.values()])
    expected = (drawn - low) / (high - low) if normalize_obs else drawn
    np.testing.assert_allclose(obs[3:], expected.astype(np.float32), rtol=1e-6)
    for _ in range(5):  # the plant itself is the same: the first three values follow it, the rest stay
        step, step_plain = observed.step(1)[0], hidden.step(1)[0]
        np.testing.assert_array_equal(step[:3], step_plain)
        np.testing.assert_array_equal(step[3:], obs[3:])
    assert observed.observation_space.contains(step)
    check_env(observed.unwrapped, skip_render_check=True)
    with pytest.raises(FMUEnvError, match="observe_parameters: no parameter is drawn at reset"):
        gym.make("BlowOut-v0", observe_parameters=True)


def test_noisy_variant_disturbs_every_step_reproducibly_and_leaves_the_others_alone():
    schedule = [1] * 40 + [0] * 80
    nominal = run(schedule)
    assert nominal["reward"].sum() == pytest.approx(97.3848, abs=1e-4)  # the deterministic id is unchanged
    noisy = [run(schedule, "BlowOutNoisy-v0", seed=s) for s in (1, 2, 1)]
    for name in ("level", "air", "reward"):
        np.testing.assert_array_equal(noisy[0][name], noisy[2][name])  # the seed fixes every step's draw
    assert not np.array_equal(noisy[0]["level"], noisy[1]["level"])
    assert not np.array_equal(noisy[0]["level"], nominal["level"])
    # drawn afresh every step, within their ranges, and reported
    env = gym.make("BlowOutNoisy-v0")
    env.reset(seed=0)
    draws = [env.step(1)[4]["disturbances"] for _ in range(50)]
    env.close()
    waves = [d["tailwater_wave"] for d in draws]
    assert len(set(waves)) == 50 and -0.2 <= min(waves) and max(waves) <= 0.2
    flows = np.array([d["valve_flow_share"] for d in draws])
    stuck = flows == 0  # the valve did not respond
    assert 0 < stuck.sum() < 25 and np.all((flows[~stuck] >= 0.5) & (flows[~stuck] <= 1.5))
    assert NOISY_DISTURBANCES["valve_flow_share"].p_stuck == 0.25


@pytest.mark.parametrize("normalize_obs", [True, False])
def test_max_time_ends_the_episode_as_terminal_and_observes_the_time(normalize_obs):
    schedule = [1] * 40 + [0] * 20
    plain = gym.make("BlowOutNoisy-v0", normalize_obs=normalize_obs)
    timed = gym.make("BlowOutNoisy-v0", normalize_obs=normalize_obs, max_time=60.0)
    assert timed.observation_space.shape == (4,)
    obs, _ = timed.reset(seed=3)
    plain_obs, _ = plain.reset(seed=3)
    np.testing.assert_array_equal(obs, np.append(plain_obs, 0.0).astype(np.float32))
    scale = 60.0 if not normalize_obs else 1.0
    for t, action in enumerate(schedule, start=1):
        obs, reward, terminated, truncated, _ = timed.step(action)
        plain_obs, plain_reward, *_ = plain.step(action)
        # the plant and its draws are the same; the time is the fourth value, and the end is terminal
        np.testing.assert_array_equal(obs[:3], plain_obs)
        assert reward == plain_reward and obs[3] == pytest.approx(t / 60.0 * scale)
        assert terminated == (t == 60) and not truncated
        assert timed.observation_space.contains(obs)
    check_env(timed.unwrapped, skip_render_check=True)
    for bad in (60.5, 0.0, float("nan")):
        with pytest.raises(ValueError, match="positive whole number of steps"):
            gym.make("BlowOut-v0", max_time=bad)


def test_the_disturbance_inputs_act_on_the_plant():
    """No valve flow, no air; the nominal inputs change nothing; a wave up pushes back on the cushion."""
    without_flow = run([1] * 10, disturbances={"valve_flow_share": 0.0})
    assert np.all(without_flow["air"] == 0) and np.all(without_flow["level"] == 1.0)
    nominal = run([1] * 10, disturbances={"valve_flow_share": 1.0, "tailwater_wave": 0.0})
    np.testing.assert_array_equal(nominal["level"], run([1] * 10)["level"])
    wave_up = run([1] * 10, disturbances={"tailwater_wave": 0.2})
    assert np.all(wave_up["level"][3:] > nominal["level"][3:])


@pytest.mark.parametrize(
    "disturbances, message",
    [
        pytest.param({"valve_flow_shar": 1.0}, "closest", id="unknown"),
        pytest.param({"water_level": 1.0}, "must be an FMU input that the actions do not drive", id="output"),
        pytest.param({"air_valve_cmd": 1.0}, "must be an FMU input that the actions do not drive", id="action"),
    ],
)
def test_bad_disturbances_are_refused_when_the_environment_is_made(disturbances, message):
    with pytest.raises(FMUEnvError, match=message):
        gym.make("BlowOut-v0", disturbances=disturbances)


def renamed_copy(fmu_path, directory, prefix="Plant."):
    """Our FMU with every variable renamed, as a user's export would name them: the
    binary addresses variables by value reference, so it runs unchanged."""
    import re
    import zipfile

    target = directory / "RenamedBlowOut.fmu"
    with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(target, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb'name="(?!time")([A-Za-z_0-9]+)"', rb'name="' + prefix.encode() + rb'\1"', data)
            dst.writestr(item, data)
    return target


def test_a_users_own_export_with_other_variable_names(blow_out_fmu, tmp_path):
    fmu = str(renamed_copy(blow_out_fmu, tmp_path))
    with pytest.raises(FMUEnvError, match="'water_level'.*closest.*'Plant.water_level'"):
        gym.make("BlowOut-v0", fmu=fmu)
    names = {
        n: "Plant." + n
        for n in ("water_level", "air_mass_total", "prev_air_valve_cmd", "air_valve_cmd", *STOCHASTIC_PARAMETERS)
    }
    ours = run([1] * 40 + [0] * 80, "BlowOutStochastic-v0", seed=5)
    theirs = run([1] * 40 + [0] * 80, "BlowOutStochastic-v0", seed=5, output_prefix="Plant.", fmu=fmu, variable_names=names)
    for key in ("reward", "obs", "level", "air"):
        np.testing.assert_array_equal(ours[key], theirs[key])


def test_initial_state_can_be_chosen_per_reset():
    env = gym.make("BlowOut-v0", normalize_obs=False)
    obs, _ = env.reset(seed=0, options={"parameters": {"w_start": 0.2}})
    assert obs[0] == pytest.approx(0.2)
    obs, _ = env.reset()
    assert obs[0] == pytest.approx(0.5)
    env.close()
