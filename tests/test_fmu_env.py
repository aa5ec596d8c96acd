"""The shared wrapper: isolation of instances, resets, failures, bad descriptions,
logging and resource use, on the blow-out FMU and on a real Simulink Compiler export."""

import gc
import logging
import math
import os
import re
import tempfile
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from envs.fmu_env import DiscreteActions, FMUEnv, FMUEnvError, Observation

SIMULINK_OBS = [
    Observation(n, -100, 100)
    for n in ("Measurement4.add", "Measurement4.integrator.signal1", "Measurement4.integrator.signal2")
]
SIMULINK_ACTIONS = DiscreteActions(["Input4.signal1.In1", "Input4.Signal2.In2"], [[0, 0], [1, 0], [0, 1], [1, 1]])


@pytest.fixture
def private_tempdir(tmp_path, monkeypatch):
    """Extracted FMU copies go here, so a test can see every folder the wrapper leaves."""
    directory = tmp_path / "extracted"
    directory.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(directory))
    return directory


def trajectory(env, actions, seed=0):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        out.append(env.step(a)[0])
    return np.array(out)


def schedule(k, length=120):
    """A different valve schedule per k, so instances that shared state would disagree."""
    rng = np.random.default_rng(k)
    return list(rng.integers(0, 2, size=length))


@pytest.mark.parametrize("count", [2, 8])
def test_instances_in_one_process_step_independently(count):
    alone = []
    for k in range(count):
        env = gym.make("BlowOut-v0")
        alone.append(trajectory(env, schedule(k)))
        env.close()
    together = [gym.make("BlowOut-v0") for _ in range(count)]
    obs = [[e.reset(seed=0)[0]] for e in together]
    for t in range(120):  # interleaved, step by step
        for k, env in enumerate(together):
            obs[k].append(env.step(schedule(k)[t])[0])
    for k, env in enumerate(together):
        np.testing.assert_array_equal(np.array(obs[k]), alone[k])
        env.close()


def test_simulink_export_instances_do_not_corrupt_each_other(simulink_fmu):
    # the export keeps global state and declares canBeInstantiatedOnlyOncePerProcess
    def make():
        return FMUEnv(simulink_fmu, SIMULINK_OBS, SIMULINK_ACTIONS, step_size=0.5)

    plans = [[1, 1, 3, 0, 2] * 4, [3, 0, 0, 2, 1] * 4]
    alone = [trajectory(make(), p) for p in plans]
    a, b = make(), make()
    obs = [[a.reset(seed=0)[0]], [b.reset(seed=0)[0]]]
    for t in range(20):
        obs[0].append(a.step(plans[0][t])[0])
        obs[1].append(b.step(plans[1][t])[0])
    np.testing.assert_array_equal(np.array(obs[0]), alone[0])
    np.testing.assert_array_equal(np.array(obs[1]), alone[1])
    assert not np.array_equal(alone[0], alone[1])
    a.close()
    b.close()


def test_reset_reproduces_the_first_episode_exactly():
    env = gym.make("BlowOutStochastic-v0")
    first = trajectory(env, schedule(3), seed=11)
    trajectory(env, schedule(4), seed=12)
    again = trajectory(env, schedule(3), seed=11)
    np.testing.assert_array_equal(first, again)
    env.close()


def test_reset_uses_fmi_reset_and_keeps_the_instance():
    env = gym.make("BlowOut-v0").unwrapped
    env.reset(seed=0)
    directory = env._instance.directory
    for _ in range(3):
        env.step(1)
        env.reset()
    assert env._instance.directory == directory
    env.close()


def test_a_discard_mid_episode_terminates_and_the_next_reset_works(caplog):
    env = gym.make("BlowOut-v0")
    reference = trajectory(env, [1] * 10)
    env.reset(seed=0)
    for _ in range(5):
        env.step(1)
    # an impossible tolerance makes the FMU's integrator give up: doStep returns Discard
    env.unwrapped.set_values({"solver_tolerance": 1e-300})
    with caplog.at_level(logging.WARNING, logger="envs.fmu_env"):
        obs, reward, terminated, truncated, info = env.step(1)
    assert terminated and not truncated
    assert info["fmu_status"] == "discard" and "step size" in info["fmu_message"]
    assert "step size" in caplog.text
    np.testing.assert_array_equal(trajectory(env, [1] * 10), reference)
    env.close()


def test_an_error_mid_episode_ends_it_and_the_next_reset_reinstantiates(private_tempdir):
    env = gym.make("BlowOut-v0")
    reference = trajectory(env, [1] * 10)
    env.reset(seed=0)
    env.step(1)
    old_copy = env.unwrapped._instance.directory
    env.unwrapped.set_values({"k_leak": -1.0})  # the model refuses to integrate
    obs, reward, terminated, truncated, info = env.step(1)
    assert truncated and not terminated and reward == 0.0
    assert "k_leak" in info["fmu_error"]
    assert obs in env.observation_space
    with pytest.raises(gym.error.ResetNeeded):
        env.step(1)
    np.testing.assert_array_equal(trajectory(env, [1] * 10), reference)
    assert env.unwrapped._instance.directory != old_copy and not os.path.exists(old_copy)
    env.close()
    assert os.listdir(private_tempdir) == []


@pytest.mark.parametrize(
    "env_id, kwargs, action, why",
    [
        pytest.param("BlowOut-v0", {}, 2, "", id="discrete_too_high"),
        pytest.param("BlowOut-v0", {}, -1, "", id="discrete_negative"),
        pytest.param("PumpStartUp-v0", {"action_space": "multi_discrete"}, [0, 0, 5, 0], "", id="multi_discrete"),
        pytest.param("BlowOut-v0", {}, math.nan, ": not a finite number", id="discrete_nan"),
        pytest.param("BlowOut-v0", {}, 0.5, ": not a whole number", id="discrete_fraction"),
        pytest.param("BlowOut-v0", {}, "1", ": not a number", id="discrete_text"),
        pytest.param(
            "PumpStartUp-v0",
            {"action_space": "multi_discrete"},
            [0, math.inf, 0, 0],
            ": not a finite number",
            id="multi_discrete_inf",
        ),
    ],
)
def test_an_action_outside_the_action_space_says_which_and_which_space(env_id, kwargs, action, why):
    env = gym.make(env_id, disable_env_checker=True, **kwargs)
    env.reset(seed=0)
    message = f"action {action!r} is not in the action space {env.action_space}{why}"
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        env.step(action)
    env.step(env.action_space.sample())  # and the episode goes on
    env.close()


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_a_parameter_that_is_not_a_finite_number_is_refused_by_name(value):
    env = gym.make("BlowOut-v0")
    with pytest.raises(FMUEnvError, match=re.escape(f"parameters must be finite numbers, not {{'w_start': {value}}}")):
        env.reset(seed=0, options={"parameters": {"w_start": value}})
    env.reset(seed=0)
    with pytest.raises(FMUEnvError, match=re.escape(f"values must be finite numbers, not {{'w_start': {value}}}")):
        env.unwrapped.set_values({"w_start": value})
    env.close()


def test_every_fmu_env_declares_its_reward_and_return_ranges():
    """The training scripts size C51's support from them; an FMUEnv that knows nothing declares the widest."""
    assert FMUEnv.reward_range == (-math.inf, math.inf) and FMUEnv.return_range is None
    blow_out, pump = gym.make("BlowOut-v0").unwrapped, gym.make("PumpStartUp-v0").unwrapped
    assert blow_out.reward_range == (-2.0, 1.0) and blow_out.return_range is None
    assert all(math.isfinite(bound) for bound in (*pump.reward_range, *pump.return_range))
    blow_out.close(), pump.close()


def test_bad_parameters_at_reset_raise_with_the_fmus_message():
    env = gym.make("BlowOut-v0")
    with pytest.raises(FMUEnvError, match="V_vessel must be positive|w_max, A_dt, V_0 and V_vessel"):
        env.reset(seed=0, options={"parameters": {"V_vessel": -1.0}})
    env.reset(seed=0)  # and the environment recovers
    env.close()


def test_training_loop_survives_failures_in_a_vector_env():
    envs_ = gym.vector.SyncVectorEnv([lambda: gym.make("BlowOut-v0")] * 2)
    envs_.reset(seed=0)
    envs_.envs[0].unwrapped.set_values({"k_leak": -1.0})
    _, _, terminated, truncated, infos = envs_.step(np.array([1, 1]))
    assert truncated[0] and not truncated[1]
    assert infos["_fmu_error"][0] and "k_leak" in infos["fmu_error"][0]
    for _ in range(3):  # autoreset brings the failed instance back
        obs, *_ = envs_.step(np.array([1, 1]))
    assert np.all(np.isfinite(obs))
    envs_.close()


def test_fmu_messages_go_to_logging_not_stdout(capfd, caplog):
    env = gym.make("BlowOut-v0")
    env.reset(seed=0)
    env.unwrapped.set_values({"k_leak": -1.0})
    with caplog.at_level(logging.DEBUG, logger="envs.fmu_env"):
        env.step(1)
    env.close()
    assert "k_leak must not be negative" in caplog.text
    captured = capfd.readouterr()
    assert "k_leak" not in captured.out


def test_ten_thousand_resets_keep_memory_and_disk_flat(private_tempdir):
    def rss_mb():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    env = gym.make("BlowOutStochastic-v0")
    for _ in range(500):  # warm up allocator and caches
        env.reset()
        env.step(1)
    before = rss_mb()
    for _ in range(10_000):
        env.reset()
        env.step(1)
    grown = rss_mb() - before
    assert grown < 3.0, f"memory grew by {grown:.1f} MB"
    assert len(os.listdir(private_tempdir)) == 1  # the one live copy
    env.close()
    assert os.listdir(private_tempdir) == []


def test_no_extracted_folders_are_leaked(private_tempdir):
    for _ in range(20):
        env = gym.make("BlowOut-v0")
        env.reset(seed=0)
        env.close()
    unclosed = gym.make("BlowOut-v0")
    unclosed.reset(seed=0)
    assert len(os.listdir(private_tempdir)) == 1
    del unclosed
    gc.collect()
    assert os.listdir(private_tempdir) == []


# ---------------------------------------------------------------- bad input, clear errors


def test_missing_fmu_file():
    with pytest.raises(FMUEnvError, match="does not exist"):
        FMUEnv("no/such/model.fmu", ["x"], DiscreteActions(["u"], [[0]]), step_size=1)


def test_unknown_variables_name_the_closest_real_ones(blow_out_fmu):
    def make(obs=("water_level",), inputs=("air_valve_cmd",), parameters=None):
        return FMUEnv(blow_out_fmu, list(obs), DiscreteActions(list(inputs), [[0], [1]]), step_size=1.0, parameters=parameters)

    with pytest.raises(FMUEnvError, match=r"observation 'water_levl'.*closest: 'water_level'"):
        make(obs=["water_levl"])
    with pytest.raises(FMUEnvError, match=r"action input 'air_valve'.*closest: 'air_valve_cmd'"):
        make(inputs=["air_valve"])
    with pytest.raises(FMUEnvError, match=r"parameter 'k_leek'.*closest: 'k_leak'"):
        make(parameters={"k_leek": 1.0})
    with pytest.raises(FMUEnvError, match="'water_level' has causality 'output'; actions must drive inputs"):
        make(inputs=["water_level"])
    with pytest.raises(FMUEnvError, match="'water_level' has causality 'output' and cannot be set"):
        make(parameters={"water_level": 0.1})


def test_observations_without_bounds_need_them(simulink_fmu):
    with pytest.raises(FMUEnvError, match="declares no finite min/max; give bounds"):
        FMUEnv(simulink_fmu, ["Measurement4.add"], SIMULINK_ACTIONS, step_size=0.5)


def test_step_must_be_a_multiple_of_a_fixed_step_fmu(simulink_fmu):
    with pytest.raises(FMUEnvError, match=r"0.3 s is not a whole multiple of the FMU's fixed step 0.5 s"):
        FMUEnv(simulink_fmu, SIMULINK_OBS, SIMULINK_ACTIONS, step_size=0.3)
    fine = FMUEnv(simulink_fmu, SIMULINK_OBS, SIMULINK_ACTIONS, step_size=0.5)
    coarse = FMUEnv(simulink_fmu, SIMULINK_OBS, SIMULINK_ACTIONS, step_size=1.5)
    fine_obs = trajectory(fine, [1, 1, 1, 3, 3, 3])
    coarse_obs = trajectory(coarse, [1, 3])  # one doStep of three FMU steps each
    np.testing.assert_array_equal(coarse_obs, fine_obs[::3])
    assert not np.array_equal(coarse_obs[1], coarse_obs[0])
    fine.close()
    coarse.close()


def test_model_exchange_only_fmus_are_refused(blow_out_fmu, tmp_path):
    # our compiled FMU, declared as model exchange only (its binary has no ME functions,
    # which is why the wrapper must refuse it from the model description alone)
    me_only = tmp_path / "MEOnly.fmu"
    with zipfile.ZipFile(blow_out_fmu) as src, zipfile.ZipFile(me_only, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = re.sub(
                    rb"<CoSimulation(.*?)</CoSimulation>", rb'<ModelExchange modelIdentifier="BlowOut"/>', data, flags=re.S
                )
            dst.writestr(item, data)
    with pytest.raises(FMUEnvError, match="supports only model exchange"):
        FMUEnv(me_only, ["water_level"], DiscreteActions(["air_valve_cmd"], [[0], [1]]), step_size=1)


def test_bad_action_descriptions(blow_out_fmu):
    with pytest.raises(FMUEnvError, match="values must be rows of 1 numbers"):
        FMUEnv(blow_out_fmu, ["water_level"], DiscreteActions(["air_valve_cmd"], [[0, 1]]), step_size=1)
    with pytest.raises(FMUEnvError, match="positive number of seconds"):
        FMUEnv(blow_out_fmu, ["water_level"], DiscreteActions(["air_valve_cmd"], [[0]]), step_size=0)


def test_one_do_step_per_environment_step_and_cheap_steps(blow_out_fmu):
    env = FMUEnv(
        blow_out_fmu, ["water_level"], DiscreteActions(["air_valve_cmd"], [[0], [1]]), step_size=2.0, max_episode_steps=3
    )
    env.reset(seed=0)
    results = [env.step(1) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]
    assert results[-1][4]["outputs"]["prev_air_valve_cmd"] == 1.0
    # the fast path calls its own function pointers: fmpy's keep the argtypes fmpy gave them
    fmpy_do_step = env._instance.fmu.dll.fmi2DoStep
    assert env._instance._do_step is not fmpy_do_step and env._instance._set is not env._instance.fmu.dll.fmi2SetReal
    env.close()


def test_snapshots_branch_an_episode_exactly():
    env = gym.make("BlowOutStochastic-v0").unwrapped
    env.reset(seed=4)
    for _ in range(10):
        env.step(1)
    snapshot = env.save_state()
    first = [env.step(k % 2)[:2] for k in range(20)]
    assert np.array_equal(env.restore_state(snapshot), snapshot.last_obs)
    again = [env.step(k % 2)[:2] for k in range(20)]
    for (obs_a, r_a), (obs_b, r_b) in zip(first, again):
        np.testing.assert_array_equal(obs_a, obs_b)
        assert r_a == r_b  # the reward's switch term comes back with the snapshot too
    env.unwrapped.set_values({"k_leak": -1.0})
    env.step(1)  # an error replaces the instance at the next reset
    env.reset()
    with pytest.raises(FMUEnvError, match="instance that is gone"):
        env.restore_state(snapshot)
    env.close()


def test_snapshots_free_their_memory(private_tempdir):
    env = gym.make("BlowOut-v0").unwrapped
    env.reset(seed=0)
    for _ in range(1000):
        env.save_state()
    gc.collect()
    assert env._instance.states == set()
    kept = env.save_state()
    env.close()  # frees the states it still holds before unloading the FMU
    del kept
    gc.collect()
