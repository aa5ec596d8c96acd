"""Off-policy evaluation: the importance-sampling estimators against exact enumeration, the
concentration bound's formulas and coverage, and the logging and estimation scripts on the
real blow-out FMU."""

import itertools
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import tyro

from conftest import load_script

REPO = Path(__file__).resolve().parents[1]

ope = load_script("scripts/ope_common.py")
ope_collect = load_script("scripts/ope_collect.py")
ope_is = load_script("scripts/ope_is.py")

THRESHOLD_01 = ope.PolicySpec(kind="threshold", epsilon=0.1)
THRESHOLD_005 = ope.PolicySpec(kind="threshold", epsilon=0.05)


# ---------------------------------------------------------------------------- exact enumeration


def toy_mdp(deterministic_plant: bool = False):
    """2 states, 2 actions, 3 steps; every probability dyadic, so that a dataset holding each
    trajectory a whole number of times proportional to its behaviour probability is exact.
    The deterministic plant has one start, fixed transitions and fixed rewards."""
    p0 = np.array([0.5, 0.5])
    transition = np.array([[[0.75, 0.25], [0.25, 0.75]], [[0.5, 0.5], [0.25, 0.75]]])  # [s, a, s']
    rewards = np.array([[[0.0, 1.0], [2.0, -1.0]], [[1.0, 3.0], [-2.0, 0.5]]])  # [s, a, two values, p 1/2 each]
    if deterministic_plant:
        p0, rewards = np.array([1.0, 0.0]), rewards[..., :1].repeat(2, -1)
        transition = np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [1.0, 0.0]]])
    behaviour = np.array([[3 / 8, 5 / 8], [7 / 8, 1 / 8]])
    evaluation = np.array([[0.2, 0.8], [0.6, 0.4]])
    return p0, transition, rewards, behaviour, evaluation


def true_values(gamma: float, deterministic_plant: bool = False, horizon: int = 3):
    """Q_t(s, a) and J of the evaluation policy by backward induction."""
    p0, transition, rewards, _, evaluation = toy_mdp(deterministic_plant)
    q, v = np.zeros((horizon, 2, 2)), np.zeros(2)
    for t in reversed(range(horizon)):
        q[t] = rewards.mean(-1) + gamma * transition @ v
        v = (evaluation * q[t]).sum(1)
    return q, float(p0 @ v)


def enumerated(deterministic_plant: bool = False, horizon: int = 3):
    """Every trajectory, repeated as often as its behaviour probability says (out of 2 * 64^3)."""
    p0, transition, rewards, behaviour, evaluation = toy_mdp(deterministic_plant)
    states, actions, rewards_out, log_ratios, counts = [], [], [], [], []
    for s0 in range(2):
        for path in itertools.product(range(2), range(2), range(2), repeat=horizon):
            s, probability, visited = s0, p0[s0], []
            for a, r_index, s_next in zip(path[0::3], path[1::3], path[2::3]):
                visited.append((s, a, rewards[s, a, r_index], math.log(evaluation[s, a] / behaviour[s, a])))
                probability *= behaviour[s, a] * 0.5 * transition[s, a, s_next]
                s = s_next
            counts.append(round(probability * 2 * 64**horizon))
            states.append([x[0] for x in visited])
            actions.append([x[1] for x in visited])
            rewards_out.append([x[2] for x in visited])
            log_ratios.append([x[3] for x in visited])
    counts = np.array(counts)
    assert counts.sum() == 2 * 64**horizon  # the multiplicities are exact

    def repeat(values):
        return np.repeat(np.array(values, dtype=float), counts, axis=0)

    episodes = ope.Episodes(
        repeat(rewards_out),
        repeat(log_ratios),
        np.ones((counts.sum(), horizon), bool),
        np.zeros((counts.sum(), horizon), np.int64),
    )
    return episodes, repeat(states).astype(int), repeat(actions).astype(int)


@pytest.mark.parametrize(
    "deterministic_plant", [pytest.param(False, id="stochastic_plant"), pytest.param(True, id="deterministic_plant")]
)
def test_importance_sampling_is_exact_on_an_enumerated_toy(deterministic_plant):
    gamma = 0.9
    q_true, j = true_values(gamma, deterministic_plant)
    e, states, actions = enumerated(deterministic_plant)
    evaluation = toy_mdp()[4]
    estimates = ope.point_estimates(e, gamma, bootstrap=0)
    assert estimates["IS"][0] == pytest.approx(j, abs=1e-12)
    assert estimates["PDIS"][0] == pytest.approx(j, abs=1e-12)
    # DR is unbiased with any value estimates
    t = np.arange(3)[None, :]
    for q in (np.random.default_rng(0).normal(size=(3, 2, 2)), q_true):
        dr_q = q[t, states, actions]
        dr_v = (evaluation[states] * q[t, states]).sum(-1)
        dr = ope.point_estimates(e, gamma, dr_q, dr_v, bootstrap=0)["DR"]
        assert dr[0] == pytest.approx(j, abs=1e-12)
    # the direct estimate with the true values is J, and on a deterministic plant so is
    # every episode's DR term: the policies' randomness is all there is, and DR removes it
    assert ope.point_estimates(e, gamma, dr_q, dr_v, bootstrap=0)["DM"][0] == pytest.approx(j, abs=1e-12)
    if deterministic_plant:
        assert dr[1] == pytest.approx(0.0, abs=1e-12)


def test_on_policy_the_weighted_estimators_are_the_mean_return():
    gamma = 0.9
    e, _, _ = enumerated()
    e.log_ratios = np.zeros_like(e.log_ratios)  # behaviour = evaluation
    mean_return = float(ope.returns(e, gamma).mean())
    estimates = ope.point_estimates(e, gamma, bootstrap=0)
    for name in ("IS", "WIS", "PDIS", "WPDIS"):
        assert estimates[name][0] == pytest.approx(mean_return, rel=1e-12)


# ---------------------------------------------------------------------------- the bound


def theorem_1_as_printed(x: np.ndarray, c: np.ndarray, delta: float) -> float:
    """Thomas et al. (2015), Theorem 1 (the thesis's eq. 33) term by term, with a threshold per sample: the
    reference that ope_common.ch_bound's short form must equal."""
    n, y, log_term = len(x), np.minimum(x, c), math.log(2 / delta)
    s_inverse = 1.0 / (1.0 / c).sum()
    scaled = y / c
    pairwise = ((scaled[:, None] - scaled[None, :]) ** 2).sum()
    return float(
        s_inverse * scaled.sum()
        - s_inverse * 7 * n * log_term / (3 * (n - 1))
        - s_inverse * math.sqrt(log_term / (n - 1) * pairwise)
    )


def test_the_bound_in_its_three_forms_and_its_inverse():
    rng = np.random.default_rng(3)
    x = rng.exponential(0.2, size=50)
    delta = 0.05
    # with c above every X, the bound is Maurer and Pontil's empirical Bernstein bound for X in [0, c]
    c = 2 * x.max()
    log_term = math.log(2 / delta)
    maurer_pontil = x.mean() - math.sqrt(2 * x.var(ddof=1) * log_term / len(x)) - 7 * c * log_term / (3 * (len(x) - 1))
    assert ope.ch_bound(x, c, delta) == pytest.approx(maurer_pontil, rel=1e-12)
    # Theorem 1 as printed, with one threshold for all, is the short form (c below max X as well)
    for c in (2 * x.max(), np.median(x)):
        assert theorem_1_as_printed(x, np.full(len(x), c), delta) == pytest.approx(ope.ch_bound(x, c, delta), rel=1e-12)
    # scale-equivariant
    assert ope.ch_bound(7 * x, 7 * c, delta) == pytest.approx(7 * ope.ch_bound(x, c, delta), rel=1e-12)
    # the confidence of the bound's own value is 1 - delta
    for delta in (0.01, 0.05, 0.3):
        lower = ope.ch_bound(x, c, delta)
        assert ope.ch_confidence(x, c, lower) == pytest.approx(1 - delta, abs=1e-9)
    with pytest.raises(SystemExit, match="needs X >= 0"):
        ope.ch_bound(np.array([0.1, -0.2, 0.3]), 1.0, 0.05)
    with pytest.raises(SystemExit, match="at least 2 episodes"):
        ope.ch_bound(np.array([0.1]), 1.0, 0.05)
    with pytest.raises(SystemExit, match="--delta must lie in"):
        ope.ch_bound(x, 1.0, 1.0)


@pytest.mark.parametrize("sigma", [0.5, 1.5])
def test_the_bound_covers_heavy_tailed_weights(sigma):
    """X = w U with log-normal weights of mean 1, so E X = 0.5, in 2,000 trials of 100: the
    bound may fail in at most delta of them (plus three standard errors of that count)."""
    rng = np.random.default_rng(11)
    trials, n, delta = 2000, 100, 0.05
    w = np.exp(sigma * rng.standard_normal((trials, n)) - sigma**2 / 2)
    x = w * rng.random((trials, n))
    failures = np.mean([ope.ch_lower_bound(row, delta, 0.05, rng).lower > 0.5 for row in x])
    assert failures <= delta + 3 * math.sqrt(delta * (1 - delta) / trials)


# ---------------------------------------------------------------------------- the real blow-out


@pytest.fixture(scope="module")
def logged():
    """Episodes of the threshold controller at epsilon 0.1 on the blow-out, and the truth of
    the one at epsilon 0.05 from seeds kept apart."""
    return {
        "behaviour": ope.collect("BlowOut-v0", THRESHOLD_01, 1000, seed=0),
        "truth": ope.collect("BlowOut-v0", THRESHOLD_005, 2000, seed=1_000_000, log_outputs=False),
    }


def estimates_for(arrays, meta, spec):
    env = gym.make(meta["env_id"])
    log_probs = ope.Policy(spec, meta["env_id"], env).log_probs(arrays["obs"])
    e = ope.episodes(arrays, log_probs[np.arange(len(arrays["action"])), arrays["action"]], 120)
    return e, ope.point_estimates(e, 1.0)


def test_on_policy_every_weight_is_one_and_the_estimators_are_the_mean():
    arrays, meta = ope.collect("BlowOutStochastic-v0", THRESHOLD_01, 200, seed=5)
    e, estimates = estimates_for(arrays, meta, THRESHOLD_01)
    assert np.abs(e.log_ratios).max() < 1e-6
    mean_return = arrays["episode_return"].mean()
    for name in ("IS", "WIS", "PDIS", "WPDIS"):
        assert estimates[name][0] == pytest.approx(mean_return, rel=1e-9)
    (g_min, g_max), _ = ope.return_bounds(meta, 120, 1.0, None, None)
    x = (ope.returns(e, 1.0) - g_min) / (g_max - g_min)
    bound = ope.ch_lower_bound(x, 0.05, 0.05, np.random.default_rng(0)).lower
    assert g_min + (g_max - g_min) * bound <= mean_return


def test_the_weights_of_two_epsilon_mixtures_have_mean_one_and_the_predicted_spread(logged):
    """Both thresholds take the same greedy action, so each step's ratio does not depend on the
    state: E rho = 1 and E rho^2 = (E_b rho_step^2)^120 exactly."""
    e, _ = estimates_for(*logged["behaviour"], THRESHOLD_005)
    rho = np.exp(ope.cumulative_log_weights(e)[:, -1])
    second_moment = ((1 - 0.05 / 2) ** 2 / (1 - 0.1 / 2) + (0.05 / 2) ** 2 / (0.1 / 2)) ** 120  # 4.80
    assert abs(rho.mean() - 1) <= 3 * math.sqrt((second_moment - 1) / e.n)
    ess = ope.weight_diagnostics(e)["ess"]
    assert e.n / second_moment / 2 <= ess <= 2 * e.n / second_moment


def test_the_estimators_agree_with_the_truth(logged):
    e, estimates = estimates_for(*logged["behaviour"], THRESHOLD_005)
    truth_returns = logged["truth"][0]["episode_return"]
    j, j_se = truth_returns.mean(), truth_returns.std(ddof=1) / math.sqrt(len(truth_returns))
    for name in ("IS", "PDIS"):
        estimate, se = estimates[name]
        assert abs(estimate - j) <= 4 * math.sqrt(se**2 + j_se**2), name
    for name in ("WIS", "WPDIS"):
        assert abs(estimates[name][0] - j) <= 4 * estimates["PDIS"][1], name


def test_the_expert_is_evaluated_on_its_own_log():
    """The expert acts on its history; on its own log its choice is each step's most likely
    action, so at the same epsilon every weight is 1 and at another each step's ratio is known."""
    arrays, meta = ope.collect("PumpStartUp-v0", ope.PolicySpec(kind="expert", epsilon=0.05), 4, seed=3, log_outputs=False)
    same = ope.evaluation_policy(ope.PolicySpec(kind="expert", epsilon=0.05), meta, arrays["obs"].shape[1:])
    e = ope.episodes(arrays, ope.evaluation_log_probs(same, arrays)[np.arange(len(arrays["action"])), arrays["action"]])
    assert np.abs(e.log_ratios).max() < 1e-6
    other = ope.evaluation_policy(ope.PolicySpec(kind="expert", epsilon=0.01), meta, arrays["obs"].shape[1:])
    log_probs = ope.evaluation_log_probs(other, arrays)[np.arange(len(arrays["action"])), arrays["action"]]
    followed = arrays["action"] == arrays["behaviour_probs"].argmax(1)
    expected = np.where(followed, math.log((0.99 + 0.01 / 24) / (0.95 + 0.05 / 24)), math.log(0.01 / 0.05))
    np.testing.assert_allclose(log_probs - arrays["behaviour_logp"], expected, rtol=1e-6)


def test_a_model_trained_with_an_action_repeat_holds_each_decision_as_in_training():
    spec = ope.PolicySpec(kind="greedy", model=str(REPO / "models/pump_start_up_qrdqn.pt"))
    arrays, meta = ope.collect(None, spec, 2, seed=100_000, log_outputs=False)
    assert meta["env_id"] == "PumpStartUpStochastic-v0" and meta["env_kwargs"] == {"observe_flow_error": True}
    assert meta["action_repeat"] == 3 and meta["max_episode_steps"] == 250  # 150 s of 0.6 s decisions
    assert arrays["episode_length"].max() <= 250 and arrays["obs"].shape[1] == 20
    assert np.all(arrays["episode_return"] > -300)  # the shipped agent starts these plants without a trip


# ---------------------------------------------------------------------------- the scripts


def run(script: str, *flags: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO / "scripts" / script), *flags], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def test_collect_and_estimate_from_the_command_line(tmp_path):
    data = tmp_path / "behaviour.npz"
    collected = run(
        "ope_collect.py",
        "--env-id",
        "BlowOut-v0",
        "--policy.kind",
        "threshold",
        "--policy.epsilon",
        "0.1",
        "--episodes",
        "40",
        "--num-envs",
        "7",
        "--out",
        str(data),
        cwd=tmp_path,
    )
    assert collected.returncode == 0, collected.stderr[-3000:]
    assert "40 episodes (0 FMU failures dropped)" in collected.stdout
    arrays, meta = ope.load_data(data)
    # the file holds what the design of the format says, and the data do not depend on the batching
    assert arrays["obs"].shape == (4800, 3) and arrays["behaviour_probs"].shape == (4800, 2)
    assert arrays["outputs"].shape[0] == 4800 and len(arrays["output_names"]) == arrays["outputs"].shape[1]
    assert meta["env_id"] == "BlowOut-v0" and meta["policy"]["kind"] == "threshold" and meta["max_episode_steps"] == 120
    again, _ = ope.collect("BlowOut-v0", THRESHOLD_01, 40, seed=0, num_envs=3)
    for key in ("obs", "action", "reward", "behaviour_logp", "episode_return"):
        order = np.lexsort((again["t"], again["episode"])) if again[key].shape[0] == 4800 else slice(None)
        mine = np.lexsort((arrays["t"], arrays["episode"])) if arrays[key].shape[0] == 4800 else slice(None)
        np.testing.assert_array_equal(arrays[key][mine], again[key][order], err_msg=key)
    assert (tmp_path / "behaviour_returns.csv").read_text().startswith("episode,seed,return,length\n")

    estimated = run(
        "ope_is.py",
        "--data",
        str(data),
        "--eval.kind",
        "threshold",
        "--eval.epsilon",
        "0.05",
        "--truth",
        str(data),
        "--threshold-return",
        "20",
        "--out-dir",
        str(tmp_path / "is"),
        cwd=tmp_path,
    )
    assert estimated.returncode == 0, estimated.stderr[-3000:]
    assert "IS-CH: J(pi_e) >= 20 with confidence" in estimated.stdout
    lines = (tmp_path / "is/ope_is.csv").read_text().splitlines()
    assert lines[0].split(",") == ope.CSV_COLUMNS
    assert [line.split(",")[0] for line in lines[1:]] == ["IS", "WIS", "PDIS", "WPDIS"]
    assert (tmp_path / "is/ope_is.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "script, flags, message",
    [
        pytest.param(
            "ope_collect.py",
            ["--env-id", "BlowOut-v0", "--policy.kind", "threshold", "--policy.epsilon", "1.5"],
            "--policy.epsilon must lie in [0, 1], not 1.5",
            id="epsilon",
        ),
        pytest.param(
            "ope_collect.py",
            ["--policy.kind", "softmax", "--policy.model", "m.pt", "--policy.temperature", "0"],
            "--policy.temperature must be > 0, not 0.0",
            id="temperature",
        ),
        pytest.param(
            "ope_collect.py",
            ["--policy.kind", "greedy", "--env-id", "BlowOut-v0"],
            "--policy.kind greedy reads a saved model: give --policy.model",
            id="no_model",
        ),
        pytest.param(
            "ope_collect.py",
            ["--policy.kind", "greedy", "--policy.model", "missing.pt"],
            "model file 'missing.pt' does not exist",
            id="missing_model",
        ),
        pytest.param(
            "ope_collect.py",
            ["--policy.kind", "threshold", "--env-id", "PumpStartUp-v0"],
            "threshold reads the blow-out's water level; PumpStartUp-v0 is not a blow-out",
            id="threshold_env",
        ),
        pytest.param(
            "ope_collect.py",
            ["--policy.kind", "expert", "--env-id", "BlowOut-v0"],
            "expert is the pump start-up's manual sequence; BlowOut-v0 is not a pump start-up",
            id="expert_env",
        ),
        pytest.param(
            "ope_collect.py",
            ["--policy.kind", "uniform", "--env-id", "BlowOt-v0"],
            "unknown environment id 'BlowOt-v0'",
            id="env_id",
        ),
        pytest.param(
            "ope_collect.py",
            ["--policy.kind", "uniform"],
            "a uniform policy has no model to take the environment from: give --env-id",
            id="no_env",
        ),
        pytest.param("ope_is.py", ["--data", "missing.npz"], "data file 'missing.npz' does not exist", id="missing_data"),
        pytest.param("ope_is.py", ["--data", "one.npz", "--eval.kind", "uniform"], "holds 1 episode(s)", id="one_episode"),
        pytest.param("ope_is.py", ["--data", "partial.npz"], "lacks behaviour_logp", id="missing_keys"),
        pytest.param("ope_is.py", ["--data", "empty.npz"], "(empty, cut short or of another kind: EOFError", id="empty"),
        pytest.param(
            "ope_is.py", ["--data", "truncated.npz"], "(empty, cut short or of another kind: BadZipFile", id="truncated"
        ),
        pytest.param(
            "ope_is.py",
            ["--data", "two.npz", "--eval.kind", "expert"],
            "expert is the pump start-up's manual sequence",
            id="expert_env_eval",
        ),
        pytest.param(
            "ope_is.py",
            ["--data", "pump_uniform.npz", "--eval.kind", "expert"],
            "the log holds only where the expert itself logged the data",
            id="expert_eval",
        ),
        pytest.param(
            "ope_is.py",
            ["--data", "two.npz", "--eval.kind", "uniform", "--return-min", "60"],
            "outside the bounds",
            id="return_bounds",
        ),
        pytest.param(
            "ope_is.py",
            ["--data", "two.npz", "--eval.kind", "greedy", "--eval.model", str(REPO / "models/pump_start_up_qrdqn.pt")],
            "but BlowOut-v0 has observation space",
            id="model_does_not_fit",
        ),
        pytest.param(
            "ope_is.py",
            ["--data", "greedy_threshold.npz", "--eval.kind", "threshold", "--eval.epsilon", "0.05"],
            "at 240 of the 240 logged steps the evaluation policy (threshold(0.6, eps=0.05)) may take an action",
            id="no_coverage",
        ),
        pytest.param(
            "ope_is.py",
            ["--data", "two.npz", "--eval.kind", "uniform", "--delta", "0"],
            "--delta must lie in (0, 1), not 0.0",
            id="delta",
        ),
    ],
)
def test_bad_inputs_stop_with_a_message(tmp_path, monkeypatch, script, flags, message):
    monkeypatch.chdir(tmp_path)
    for episodes, name in ((1, "one.npz"), (2, "two.npz")):
        ope.save(name, *ope.collect("BlowOut-v0", THRESHOLD_01, episodes, log_outputs=False))
    arrays, meta = ope.collect("BlowOut-v0", THRESHOLD_01, 2, log_outputs=False)
    del arrays["behaviour_logp"]
    ope.save("partial.npz", arrays, meta)
    Path("empty.npz").touch()
    Path("truncated.npz").write_bytes(Path("two.npz").read_bytes()[:300])
    if "greedy_threshold.npz" in flags:
        greedy = ope.PolicySpec(kind="threshold", epsilon=0.0)
        ope.save("greedy_threshold.npz", *ope.collect("BlowOut-v0", greedy, 2, log_outputs=False))
    if "pump_uniform.npz" in flags:
        uniform = ope.PolicySpec(kind="uniform")
        ope.save("pump_uniform.npz", *ope.collect("PumpStartUp-v0", uniform, 2, log_outputs=False))
    module = {"ope_collect.py": ope_collect, "ope_is.py": ope_is}[script]
    with pytest.raises(SystemExit) as stopped:
        module.main(tyro.cli(module.Args, args=flags))
    assert message in str(stopped.value)


def test_coverage_benchmark_end_to_end(tmp_path, capsys):
    ope_coverage = load_script("scripts/benchmarks/ope_coverage.py")
    summary = ope_coverage.main(
        ope_coverage.Args(
            env_id="BlowOut-v0", trials=3, episodes_per_trial=40, truth_episodes=100, jobs=1, out_dir=str(tmp_path)
        )
    )
    assert [s["estimator"] for s in summary] == ["IS", "WIS", "PDIS", "WPDIS"]
    header = (tmp_path / "ope_coverage_summary.csv").read_text().splitlines()[0]
    assert header.split(",") == ope_coverage.SUMMARY_COLUMNS
    assert (tmp_path / "ope_coverage.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| IS | " in capsys.readouterr().out
    # the truth is reused by a second behaviour policy in the same folder
    truth_written = (tmp_path / "truth.npz").stat().st_mtime_ns
    ope_coverage.main(
        ope_coverage.Args(
            env_id="BlowOut-v0",
            behaviour=THRESHOLD_005,
            trials=2,
            episodes_per_trial=20,
            truth_episodes=100,
            jobs=1,
            bounds=("ch",),
            out_dir=str(tmp_path),
        )
    )
    assert (tmp_path / "truth.npz").stat().st_mtime_ns == truth_written
    # all successes: the interval [0.9638, 1] of the exact binomial for 100 of 100
    low, high = ope_coverage.clopper_pearson(100, 100)
    assert low == pytest.approx(0.96378, abs=1e-5) and high == 1.0
