"""The analysis scripts of scripts/, end to end on tiny real training runs made here."""

import csv
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import tyro

from conftest import DATA_DIR, load_script

REPO = Path(__file__).resolve().parents[1]

common = load_script("scripts/analysis_common.py")
curves = load_script("scripts/plot_learning_curves.py")
rollout = load_script("scripts/plot_rollout.py")
distributions = load_script("scripts/analyze_distributions.py")
learnt_vs_true = load_script("scripts/learnt_vs_true.py")
reproduce = load_script("scripts/benchmarks/reproduce_thesis.py")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# one torch thread per run: the tiny networks are ten times slower with two on a busy two-core machine
SUBPROCESS_ENV = dict(os.environ, OMP_NUM_THREADS="1")
TINY_BLOW_OUT = [
    "--env-id",
    "BlowOut-v0",
    "--total-timesteps",
    "2000",
    "--learning-starts",
    "500",
    "--buffer-size",
    "1000",
    "--batch-size",
    "32",
    "--target-network-frequency",
    "500",
    "--eval-episodes",
    "1",
    "--save-model",
]
TINY_PUMP = [
    "--env-id",
    "PumpStartUp-v0",
    "--total-timesteps",
    "600",
    "--learning-starts",
    "300",
    "--buffer-size",
    "600",
    "--batch-size",
    "32",
    "--target-network-frequency",
    "300",
    "--eval-episodes",
    "1",
    "--save-model",
]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, Path]:
    """Saved models of three tiny real runs, trained side by side: QR-DQN and C51 on the
    blow-out, QR-DQN on the pump start-up."""
    root = tmp_path_factory.mktemp("trained")
    plan = {"qrdqn": ("qrdqn", TINY_BLOW_OUT), "c51": ("c51", TINY_BLOW_OUT), "pump": ("qrdqn", TINY_PUMP)}
    processes = {}
    for key, (algo, flags) in plan.items():
        (root / key).mkdir()
        processes[key] = subprocess.Popen(
            [sys.executable, str(REPO / "algos" / f"{algo}.py"), *flags],
            cwd=root / key,
            env=SUBPROCESS_ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
    models = {}
    for key, process in processes.items():
        output, _ = process.communicate(timeout=300)
        assert process.returncode == 0, output[-3000:]
        (models[key],) = (root / key / "runs").glob(f"*/{plan[key][0]}.pt")
    return models


def read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


def assert_png(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 5000


# --- the 1-Wasserstein distance ----------------------------------------------------------------


def test_w1_of_a_distribution_with_itself_is_zero(trained):
    rng = np.random.default_rng(0)
    values, weights = rng.normal(size=50), rng.random(50)
    assert common.wasserstein_1(values, weights, values, weights) == 0.0
    for key in ("qrdqn", "c51"):
        model, _ = common.load_saved_model(trained[key])
        v, w = common.return_distributions(model, np.array([[1.0, 0.0, 1.0]], dtype=np.float32))
        assert common.wasserstein_1(v[0, 1], w[0, 1], v[0, 1], w[0, 1]) == pytest.approx(0.0, abs=1e-12)
        assert np.allclose(w.sum(-1), 1.0, atol=1e-5)


def test_w1_matches_hand_computations():
    # W1 = integral of |F_u - F_v|
    # {0: 1/4, 1: 3/4} against a Dirac at 0.5: |1/4 - 0| on [0, 0.5), |1/4 - 1| on [0.5, 1)
    assert common.wasserstein_1([0, 1], [0.25, 0.75], [0.5], [1.0]) == pytest.approx(0.25 * 0.5 + 0.75 * 0.5)
    # equal weights (quantiles): {0, 1} against {0, 2} differ by 1/2 on [1, 2)
    assert common.wasserstein_1([0, 1], None, [0, 2], None) == pytest.approx(0.5)
    # categorical on the atoms 0..3: CDFs 0.1 0.3 0.6 and 0.4 0.7 0.9, gaps 0.3 + 0.4 + 0.3
    atoms = [0, 1, 2, 3]
    assert common.wasserstein_1(atoms, [0.1, 0.2, 0.3, 0.4], atoms, [0.4, 0.3, 0.2, 0.1]) == pytest.approx(1.0)


# --- learning curves -----------------------------------------------------------------------------


def write_run(folder: Path, steps, values) -> None:
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(folder))
    for step, value in zip(steps, values):
        writer.add_scalar("charts/episodic_return", value, step)
    writer.close()


def test_learning_curves_mean_std_smoothing_and_thinning(tmp_path):
    write_run(tmp_path / "runs/BlowOut-v0__qrdqn__1__0", [120, 240, 360, 480], [0.0, 1.0, 2.0, 3.0])
    write_run(tmp_path / "runs/BlowOut-v0__qrdqn__2__0", [120, 240, 360, 480, 600], [2.0, 3.0, 4.0, 5.0, 9.0])
    write_run(tmp_path / "runs/BlowOut-v0__c51__1__0", [100, 300], [10.0, 20.0])
    png, path = curves.main(curves.Args(runs=(str(tmp_path / "runs"),), out=str(tmp_path / "lc")))
    assert_png(png)
    columns, rows = read_csv(path)
    assert columns == ["algorithm", "episode", "mean", "std", "n_runs"]
    qr = [r for r in rows if r["algorithm"] == "QR-DQN"]
    assert [int(r["episode"]) for r in qr] == [1, 2, 3, 4]  # cut to the shorter run
    assert [float(r["mean"]) for r in qr] == [1.0, 2.0, 3.0, 4.0]
    assert all(float(r["std"]) == 1.0 and r["n_runs"] == "2" for r in qr)

    _, path = curves.main(
        curves.Args(runs=(str(tmp_path / "runs/*"),), match="__qrdqn__", moving_average=2, every=2, out=str(tmp_path / "lc2"))
    )
    _, rows = read_csv(path)
    # trailing means of two: run 1 (0, .5, 1.5, 2.5), run 2 (2, 2.5, 3.5, 4.5); episodes 1 and 3 drawn
    assert [(r["episode"], float(r["mean"])) for r in rows] == [("1", 1.0), ("3", 2.5)]

    _, path = curves.main(curves.Args(runs=(str(tmp_path / "runs/*"),), x="step", out=str(tmp_path / "lc3")))
    columns, rows = read_csv(path)
    assert columns[1] == "step"
    c51 = [(int(r["step"]), float(r["mean"])) for r in rows if r["algorithm"] == "C51"]
    assert c51 == [(100, 10.0), (300, 20.0)]
    qr = [(int(r["step"]), float(r["mean"])) for r in rows if r["algorithm"] == "QR-DQN"]
    assert qr == [(120, 1.0), (240, 2.0), (360, 3.0), (480, 4.0)]  # the steps both runs cover


def test_learning_curves_of_real_runs_from_the_command_line(trained, tmp_path):
    runs = [str(trained[k].parent) for k in ("qrdqn", "c51")]
    result = subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts/plot_learning_curves.py"),
            "--runs",
            *runs,
            "--moving-average",
            "3",
            "--every",
            "2",
            "--reference",
            "97.38",
            "--reference-label",
            "best schedule",
            "--out",
            str(tmp_path / "curves"),
        ],
        capture_output=True,
        text=True,
        env=SUBPROCESS_ENV,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert_png(tmp_path / "curves.png")
    columns, rows = read_csv(tmp_path / "curves.csv")
    assert columns == ["algorithm", "episode", "mean", "std", "n_runs"]
    assert {r["algorithm"] for r in rows} == {"QR-DQN", "C51"}
    assert len(rows) >= 2 * 7  # 16 episodes of 120 steps each, every second one


def test_learning_curves_say_when_no_run_matches(tmp_path):
    with pytest.raises(SystemExit, match="no TensorBoard runs match"):
        curves.main(curves.Args(runs=(str(tmp_path / "nothing*"),)))
    write_run(tmp_path / "runs/BlowOut-v0__qrdqn__1__0", [120], [1.0])
    with pytest.raises(SystemExit, match="no TensorBoard runs match .* --match"):
        curves.main(curves.Args(runs=(str(tmp_path / "runs/*"),), match="__iqn__"))
    with pytest.raises(SystemExit, match="none of the 1 matching runs has the scalar 'eval/episodic_return'"):
        curves.main(curves.Args(runs=(str(tmp_path / "runs/*"),), tag="eval/episodic_return"))


# --- rollouts ------------------------------------------------------------------------------------


def test_rollout_of_the_blow_out(trained, tmp_path, capsys):
    png, path = rollout.main(rollout.Args(model=str(trained["qrdqn"]), out_dir=str(tmp_path)))
    assert_png(png)
    columns, rows = read_csv(path)
    assert columns[:6] == ["episode", "seed", "step", "time", "action", "reward"]
    assert {"reward_water_level", "reward_air", "reward_switch", "water_level", "air_valve_position"} <= set(columns)
    assert len(rows) == 121 and rows[0]["action"] == "" and float(rows[-1]["time"]) == 120.0
    out = capsys.readouterr().out
    episode_return = sum(float(r["reward"]) for r in rows[1:])
    assert f"return {episode_return:.4f}" in out
    for term in ("water_level", "air", "switch"):
        assert f"{term} " in out
        assert sum(float(r[f"reward_{term}"]) for r in rows[1:]) == pytest.approx(
            float(out.split(f"  {term}")[1].split()[0]), abs=1e-3
        )


def test_rollout_of_the_pump_start_up_with_parameters(trained, tmp_path, capsys):
    png, path = rollout.main(rollout.Args(model=str(trained["pump"]), out_dir=str(tmp_path), parameters={"H_st": 27.2}))
    assert_png(png)
    columns, rows = read_csv(path)
    assert {
        "rotational_speed_rpm",
        "torque",
        "flow_rate",
        "ball_valve_position",
        "guide_vane_opening",
        "air_valve_switch",
        "ball_valve_switch",
        "guide_vane_action",
        "command_air_valve_cmd",
        "command_guide_vane_cmd",
        "reward_timeout",
        "reward_shutdown",
    } <= set(columns)
    row = rows[5]
    assert float(row["rotational_speed_rpm"]) == pytest.approx(float(row["rotational_speed"]) * 60 / (2 * np.pi))
    assert float(rows[1]["time"]) == pytest.approx(0.2)
    assert "timeout" in capsys.readouterr().out


def test_rollout_of_the_shipped_start_up_beside_the_expert(tmp_path, capsys):
    png, path = rollout.main(
        rollout.Args(
            model=str(REPO / "models" / "pump_start_up_qrdqn.pt"),
            env_id="PumpStartUp-v0",
            with_expert=True,
            out_dir=str(tmp_path),
        )
    )
    assert_png(png)
    _, rows = read_csv(path)
    learnt = [r for r in rows if r["episode"] == "0"]
    expert = [r for r in rows if r["episode"] == "1"]
    assert float(learnt[1]["time"]) == pytest.approx(0.6)  # the model decides every 3 FMU steps of 0.2 s
    assert float(expert[1]["time"]) == pytest.approx(0.2) and float(expert[-1]["time"]) == pytest.approx(82.4)
    assert float(learnt[-1]["time"]) < 82.4 and float(learnt[-1]["episode_done"]) == 1.0
    assert "expert, seed 0: return -107.0" in capsys.readouterr().out


def test_shipped_start_ups_side_by_side_each_labelled_by_its_algorithm(tmp_path, capsys):
    models = [str(REPO / "models" / f"pump_start_up_{algo}.pt") for algo in ("qrdqn", "iqn")]
    png, path = rollout.main(
        rollout.Args(model=models[0], compare=models[1:], env_id="PumpStartUp-v0", with_expert=True, out_dir=str(tmp_path))
    )
    assert_png(png)
    _, rows = read_csv(path)
    assert sorted({r["episode"] for r in rows}) == ["0", "1", "2"]  # QR-DQN, IQN, the expert
    ends = {episode: [r for r in rows if r["episode"] == episode][-1] for episode in ("0", "1")}
    assert all(float(end["episode_done"]) == 1.0 and float(end["time"]) < 82.4 for end in ends.values())
    printed = capsys.readouterr().out
    assert "QR-DQN: episode 0 (seed 0)" in printed and "IQN: episode 1 (seed 0)" in printed


def test_the_operators_view_sets_the_learnt_quantiles_beside_the_realised_return_to_go(tmp_path):
    """--quantiles on a shipped FQF start-up (quantiles of unequal widths) over 10 noisy plants: each decision's row
    holds the chosen action's learnt quantiles and the discounted return realised from it."""
    model_path = REPO / "models" / "pump_start_up_fqf.pt"
    png, path = rollout.main(
        rollout.Args(model=str(model_path), env_id="PumpStartUpNoisy-v0", quantiles=True, episodes=10, out_dir=str(tmp_path))
    )
    assert_png(tmp_path / "rollout_quantiles.png")
    _, rows = read_csv(path)
    model, saved = common.load_saved_model(model_path)
    gamma = saved["args"]["gamma"]
    for episode in range(10):
        steps = [r for r in rows if r["episode"] == str(episode)]
        assert steps[-1]["return_to_go"] == "" and steps[-1]["learnt_q50"] == ""  # no decision at the last observation
        for here, after in zip(steps[:-1], steps[1:]):
            to_go_after = float(after["return_to_go"]) if after["return_to_go"] else 0.0
            assert float(here["return_to_go"]) == pytest.approx(float(after["reward"]) + gamma * to_go_after)
            quantiles = [float(here[c]) for c in rollout.QUANTILE_COLUMNS]
            assert quantiles == sorted(quantiles)
    env = common.make_env("PumpStartUpNoisy-v0", saved)
    obs, _ = env.reset(seed=0)
    values, weights = common.return_distributions(model, obs[None])
    action = int(common.greedy_actions(model, obs[None])[0])
    cumulative = np.cumsum(weights[0, action][np.argsort(values[0, action])])
    median = np.sort(values[0, action])[np.searchsorted(cumulative, 0.5 - 1e-12)]
    assert float(rows[0]["learnt_q50"]) == pytest.approx(median) and rows[0]["action"] == ""
    assert int(rows[1]["action"]) == action
    env.close()


def test_with_expert_needs_a_pump_start_up(trained, tmp_path):
    with pytest.raises(SystemExit, match="--with-expert needs a pump start-up environment"):
        rollout.main(rollout.Args(model=str(trained["qrdqn"]), with_expert=True, out_dir=str(tmp_path)))


# --- return distributions ------------------------------------------------------------------------


@pytest.mark.parametrize("key", ["qrdqn", "c51"])
def test_distribution_analysis(trained, tmp_path, key, capsys):
    paths = distributions.main(
        distributions.Args(model=str(trained[key]), grid_points=5, levels=(0.43, 1.0), pair=(0.43, 1.0), out_dir=str(tmp_path))
    )
    for name in ("distributions.png", "pair.png", "w1_heatmap.png", "variance.png"):
        assert_png(paths[name])
    columns, rows = read_csv(paths["distributions.csv"])
    assert columns == ["level", "action", "atom", "value", "weight"]
    for level in ("0.43", "1.0"):
        for action in ("0", "1"):
            weights = [float(r["weight"]) for r in rows if r["level"] == level and r["action"] == action]
            assert sum(weights) == pytest.approx(1.0, abs=1e-4)
    columns, rows = read_csv(paths["w1_heatmap.csv"])
    assert columns == ["level_a", "level_b", "w1"]
    w1 = np.array([float(r["w1"]) for r in rows]).reshape(5, 5)
    assert np.all(np.diag(w1) == 0) and np.allclose(w1, w1.T) and w1.max() > 0
    columns, rows = read_csv(paths["variance.csv"])
    assert columns == ["level", "mean", "variance", "std"]
    assert [float(r["level"]) for r in rows] == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert "training start level 1" in capsys.readouterr().out

    # the pair's W1 from the CSV, by hand, and the heatmap's corner from the model itself
    model, _ = common.load_saved_model(trained[key])
    obs = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]], dtype=np.float32)  # levels 0 and 1, previous action 1
    v, w = common.return_distributions(model, obs)
    # float32 networks evaluated in a batch of 5 there and of 2 here agree to rounding, not bit for bit
    assert w1[0, 4] == pytest.approx(common.wasserstein_1(v[0, 1], w[0, 1], v[1, 1], w[1, 1]), rel=1e-5)


def test_learnt_against_true(trained, tmp_path, capsys):
    # from half a runner the plant's leakage and submergence move the level whatever the tiny model does
    summary = learnt_vs_true.main(
        learnt_vs_true.Args(model=str(trained["qrdqn"]), episodes=4, level=0.5, out_dir=str(tmp_path))
    )
    assert_png(tmp_path / "learnt_vs_true.png")
    columns, rows = read_csv(tmp_path / "learnt_vs_true.csv")
    assert columns == ["source", "index", "seed", "value", "weight", "undiscounted_return"]
    true = [r for r in rows if r["source"] == "true"]
    learnt = [r for r in rows if r["source"] == "learnt"]
    assert [r["seed"] for r in true] == ["0", "1", "2", "3"] and len(learnt) == 50  # qrdqn.py's default --n-quantiles
    w1 = common.wasserstein_1(
        [float(r["value"]) for r in learnt], [float(r["weight"]) for r in learnt], [float(r["value"]) for r in true], None
    )
    assert summary["w1"] == pytest.approx(w1)
    returns = [float(r["value"]) for r in true]
    assert summary["w1_relative"] == pytest.approx(w1 / (max(returns) - min(returns)))
    assert len(set(returns)) == 4  # the plant differs between the episodes
    columns, (row,) = read_csv(tmp_path / "learnt_vs_true_summary.csv")
    assert columns == learnt_vs_true.SUMMARY_COLUMNS
    assert row["env_id"] == "BlowOutStochastic-v0" and row["initial_observation"] == "0.5 0 0"
    assert row["fixed"] == "w_start=0.25" and "k_leak" in row["drawn"] and "w_start" not in row["drawn"]
    out = capsys.readouterr().out
    assert "the same initial state: w_start=0.25 fixed" in out and "relative to the range" in out


def test_learnt_against_true_on_the_noisy_plant_after_10_seconds_as_json(trained, tmp_path, capsys):
    """From half a runner every episode follows the greedy policy for 10 s on the same noise, then draws its own
    (the waves move the level even with the valve closed); the JSON holds
    every number, W1 as scipy.stats.wasserstein_distance computes it."""
    from scipy.stats import wasserstein_distance

    path = tmp_path / "numbers.json"
    learnt_vs_true.main(
        learnt_vs_true.Args(
            model=str(trained["qrdqn"]),
            env_id="BlowOutNoisy-v0",
            episodes=5,
            level=0.5,
            steps=60,
            state_after=10.0,
            json=str(path),
            out_dir=str(tmp_path),
        )
    )
    numbers = json.loads(path.read_text())
    assert set(numbers) == {
        "w1",
        "w1_over_range",
        "range",
        "w1_between_halves",
        "w1_between_halves_over_range",
        "state_after",
        "true",
        "learnt",
    }
    assert numbers["state_after"] == 10.0
    _, rows = read_csv(tmp_path / "learnt_vs_true.csv")
    true = np.array([float(r["value"]) for r in rows if r["source"] == "true"])
    values = np.array([float(r["value"]) for r in rows if r["source"] == "learnt"])
    weights = np.array([float(r["weight"]) for r in rows if r["source"] == "learnt"])
    assert numbers["w1"] == pytest.approx(wasserstein_distance(values, true, weights, None), rel=1e-6)
    assert numbers["range"] == pytest.approx(true.max() - true.min()) and len(set(true)) == 5  # the noise differs
    assert numbers["w1_over_range"] == pytest.approx(numbers["w1"] / numbers["range"])
    # the resolution: the first two episodes' true returns against the next two (five episodes: the fifth is left over)
    assert numbers["w1_between_halves"] == pytest.approx(wasserstein_distance(true[:2], true[2:4]), rel=1e-9)
    assert numbers["w1_between_halves_over_range"] == pytest.approx(numbers["w1_between_halves"] / numbers["range"])
    for source, sample in (("true", true), ("learnt", values)):
        assert set(numbers[source]) == {"mean", "std", "quantiles"}
        quantiles = list(numbers[source]["quantiles"].values())
        assert list(numbers[source]["quantiles"]) == ["0.05", "0.25", "0.5", "0.75", "0.95"]
        assert quantiles == sorted(quantiles) and sample.min() <= quantiles[0] and quantiles[-1] <= sample.max()
    assert numbers["true"]["mean"] == pytest.approx(true.mean()) and numbers["true"]["std"] == pytest.approx(true.std())
    out = capsys.readouterr().out
    assert "the same state after 10 s of the greedy policy" in out
    assert "drawn anew at every reset (seed 0)" in out
    assert "drawn at every step (seeds 0..4 from 10 s): tailwater_wave, valve_flow_share" in out


def test_learnt_against_true_stops_where_a_timed_plant_ends(tmp_path, capsys):
    """On BlowOutNoisy-v0 with max_time 120 (the QR-DQN seed-1 model of BENCHMARKS.md §5) the truth from 100 s is the
    return of the 20 s left: every episode ends there in a terminal state, so no return can exceed
    sum_k<20 gamma^k (a reward is at most 1), where running on for 688 steps would give about 50."""
    summary = learnt_vs_true.main(
        learnt_vs_true.Args(
            model=str(REPO / "benchmarks/learnt_vs_true/timed/models/qrdqn_seed1.pt"),
            episodes=4,
            state_after=100.0,
            out_dir=str(tmp_path),
        )
    )
    _, rows = read_csv(tmp_path / "learnt_vs_true.csv")
    true = np.array([float(r["value"]) for r in rows if r["source"] == "true"])
    assert len(true) == 4 and np.all(true <= (1 - 0.99**20) / (1 - 0.99))
    assert summary["env_id"] == "BlowOutNoisy-v0"
    assert "4 episodes, each of which ended in a terminal state within 20 steps" in capsys.readouterr().out


def test_learnt_against_true_writes_null_ratios_where_the_truth_has_no_range(tmp_path):
    """The IQN seed-1 model of BENCHMARKS.md §5 (kept as §9's timed neutral run) holds the level in the band
    with the valve shut for the last 10 s, whatever the noise: every true return is the same, so there is no
    range to divide by, and the JSON says null (strict JSON has no NaN)."""
    learnt_vs_true.main(
        learnt_vs_true.Args(
            model=str(REPO / "benchmarks/risk/timed/models/neutral__seed1.pt"),
            episodes=4,
            state_after=110.0,
            out_dir=str(tmp_path),
            json=str(tmp_path / "numbers.json"),
        )
    )

    def refuse(constant):
        raise AssertionError(f"{constant} in the JSON")

    numbers = json.loads((tmp_path / "numbers.json").read_text(), parse_constant=refuse)
    assert numbers["range"] == 0 and numbers["true"]["std"] == 0 and numbers["w1"] > 0
    assert numbers["w1_over_range"] is None and numbers["w1_between_halves_over_range"] is None


def test_learnt_against_true_as_a_mixture_over_drawn_starts(trained, tmp_path, capsys):
    """Every episode draws its own plant and start; the learnt side is each start's learnt
    distribution (greedy action) in equal shares."""
    from scipy.stats import wasserstein_distance

    model, _ = common.load_saved_model(trained["qrdqn"])
    summary = learnt_vs_true.main(
        learnt_vs_true.Args(model=str(trained["qrdqn"]), episodes=6, steps=30, mixture=True, out_dir=str(tmp_path))
    )
    _, rows = read_csv(tmp_path / "learnt_vs_true.csv")
    true = np.array([float(r["value"]) for r in rows if r["source"] == "true"])
    values = np.array([float(r["value"]) for r in rows if r["source"] == "learnt"])
    weights = np.array([float(r["weight"]) for r in rows if r["source"] == "learnt"])
    starts = np.stack([gym.make("BlowOutStochastic-v0").reset(seed=seed)[0] for seed in range(6)])
    per_start, _ = common.return_distributions(model, starts)
    expected = per_start[np.arange(6), common.greedy_actions(model, starts)].ravel()
    np.testing.assert_allclose(values, expected, rtol=1e-6)
    assert weights.sum() == pytest.approx(1.0) and len(set(true)) > 1
    assert summary["w1"] == pytest.approx(wasserstein_distance(values, true, weights, None), rel=1e-6)
    assert summary["initial_observation"] == "mixture over 6 drawn starts"
    assert "6 episodes of BlowOutStochastic-v0, each from its own plant and start (seeds 0..5)" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="--mixture draws every episode's start"):
        learnt_vs_true.main(learnt_vs_true.Args(model=str(trained["qrdqn"]), mixture=True, level=0.5))


def test_true_returns_come_from_the_stochastic_variant():
    assert learnt_vs_true.stochastic_variant("BlowOut-v0") == "BlowOutStochastic-v0"
    assert learnt_vs_true.stochastic_variant("BlowOutStochastic-v0") == "BlowOutStochastic-v0"
    with pytest.raises(SystemExit, match="--env-id"):
        learnt_vs_true.stochastic_variant("CartPole-v1")


def test_monte_carlo_episodes_run_until_the_discount_is_spent():
    env = gym.make("BlowOut-v0")
    assert learnt_vs_true.monte_carlo_steps(0.9995, env) == 13_813  # 0.9995^13813 <= 1e-3 < 0.9995^13812
    assert learnt_vs_true.monte_carlo_steps(1.0, env) == 120  # undiscounted: the time limit
    env.close()


# --- thesis reproduction -------------------------------------------------------------------------


def test_every_default_that_is_not_table_7_1_says_the_tables_value_in_its_help():
    """reproduce_thesis.py runs Table 7.1; where a script's default differs from it, the flag's help names the
    table's value (the number reproduce_thesis.py passes), so that --help tells which defaults come from where."""
    for algo in reproduce.ALGORITHMS:
        path = REPO / "algos" / f"{algo}.py"
        script = common.import_script(str(path))
        source = path.read_text()
        helps = dict(re.findall(r'\n    (\w+): [^\n]+ = [^\n]+\n    """(.*?)"""', source, re.S))  # a docstring below
        helps.update(re.findall(r"\n    (\w+): [^\n]*? = [^\n]*?  # ([^\n]*)", source))  # or a comment beside,
        helps.update(re.findall(r"\n    (\w+): [^\n]+ = \(\n        [^\n]*?  # ([^\n]*)\n    \)", source))  # wrapped
        flags = reproduce.settings(algo, reproduce.THESIS_TIMESTEPS, fqf_table_settings=True)
        parsed = tyro.cli(script.Args, args=[p for k, v in flags.items() for p in (f"--{k}", str(v))])
        defaults = script.Args()
        differ = [
            k.replace("-", "_")
            for k in flags
            if getattr(defaults, k.replace("-", "_")) != getattr(parsed, k.replace("-", "_"))
        ]
        assert {"batch_size", "gamma", "learning_starts"} <= set(differ), algo
        for name in differ:
            numbers = [float(n) for n in re.findall(r"\d[\d,]*\.?\d*(?:e-?\d+)?", helps[name].replace(",", ""))]
            assert "Table 7.1" in helps[name] and float(getattr(parsed, name)) in numbers, (algo, name, helps[name])


def test_reproduction_dry_run_and_quick_run_settings(capsys, tmp_path):
    reproduce.main(reproduce.Args(dry_run=True, out_dir=str(tmp_path)))
    lines = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("#")]
    assert len(lines) == 5 * 6
    assert all(
        "--env-id BlowOut-v0" in line and "--total-timesteps 305000" in line and "--save-model" in line for line in lines
    )
    assert sum("--learning-rate 0.02 --fraction-lr 1e-08" in line for line in lines) == 6
    assert not (tmp_path / "logs").exists()
    quick = reproduce.settings("qrdqn", 3050, fqf_table_settings=True)
    assert (quick["learning-starts"], quick["buffer-size"], quick["target-network-frequency"], quick["batch-size"]) == (
        1229,
        1229,
        100,
        1024,
    )
    assert "num-fractions" not in reproduce.settings("fqf", 305_000, fqf_table_settings=False)


def test_reproduction_keeps_the_runs_that_finished_when_one_fails(tmp_path, monkeypatch, capsys):
    algos = tmp_path / "algos"
    algos.mkdir()
    shutil.copy(REPO / "algos" / "qrdqn.py", algos / "qrdqn.py")
    (algos / "c51.py").write_text("raise SystemExit('c51 broke')\n")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    with pytest.raises(SystemExit, match=r"1 of 2 runs failed \(the figure shows the others\):\n  c51 seed 1: exit 1"):
        reproduce.main(
            reproduce.Args(
                algos=("qrdqn", "c51"),
                seeds=(1,),
                total_timesteps=600,
                jobs=2,
                algos_dir=str(algos),
                out_dir=str(tmp_path / "out"),
            )
        )
    out = tmp_path / "out"
    assert "c51 broke" in (out / "logs/c51__seed1.log").read_text()
    assert (out / "logs/qrdqn__seed1.log").read_text().startswith("$ ")
    (run,) = (out / "runs").iterdir()
    assert run.name.startswith("BlowOut-v0__qrdqn__1__") and (run / "qrdqn.pt").is_file()
    assert_png(out / "learning_curves.png")
    _, rows = read_csv(out / "learning_curves.csv")
    assert {r["algorithm"] for r in rows} == {"QR-DQN"}
    assert "best return 97.3848" in capsys.readouterr().out


def test_migrate_models_drops_a_flag_removed_later_and_keeps_the_rest(tmp_path, capsys):
    """A model of today's form with FQF's --ent-coef (removed after the others): the flag goes, or stays under
    removed_flags where it was not the old default; its risk measure and weights stay."""
    migrate = load_script("scripts/migrate_models.py")
    shipped = torch.load(REPO / "models" / "pump_start_up_fqf.pt", weights_only=False)
    for ent_coef, removed in [(0.0, None), (0.05, {"ent_coef": 0.05})]:
        path = tmp_path / f"fqf_{ent_coef}.pt"
        torch.save({**shipped, "args": {**shipped["args"], "risk": "cvar:0.1", "ent_coef": ent_coef}}, path)
        assert migrate.main(migrate.Args(models=[str(path)])) == 0
        assert f"{path}: converted" in capsys.readouterr().out
        converted = torch.load(path, weights_only=False)
        assert converted["args"] == {**shipped["args"], "risk": "cvar:0.1"}
        assert converted.get("removed_flags") == removed
        for name, weights in shipped["model_state_dict"].items():
            assert torch.equal(converted["model_state_dict"][name], weights)


# --- bad inputs ----------------------------------------------------------------------------------


def test_model_files_that_are_not_ours(trained, tmp_path):
    with pytest.raises(SystemExit, match="does not exist"):
        common.load_saved_model(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(SystemExit, match="is not a model saved by one of the algos/ scripts"):
        common.load_saved_model(tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(SystemExit, match="lacks their 'args'"):
        common.load_saved_model(tmp_path / "other.pt")
    saved = torch.load(trained["qrdqn"], weights_only=True)
    saved["args"]["exp_name"] = "my_qrdqn"
    torch.save(saved, tmp_path / "renamed.pt")
    with pytest.raises(SystemExit, match="no script .*my_qrdqn.py.*--algo-script"):
        common.load_saved_model(tmp_path / "renamed.pt")
    shutil.copy(REPO / "algos" / "qrdqn.py", tmp_path / "my_qrdqn.py")
    model, _ = common.load_saved_model(tmp_path / "renamed.pt", tmp_path / "my_qrdqn.py")
    assert model.q_values(torch.zeros(1, 3)).shape == (1, 2)
    with pytest.raises(SystemExit, match="does not fit .*c51.py.*--algo-script"):
        common.load_saved_model(trained["qrdqn"], REPO / "algos" / "c51.py")


def test_a_model_saved_before_issue_47_is_named_and_migrate_models_converts_it(tmp_path, capsys):
    """IQN and FQF models saved before the flags were renamed (risk_measure/risk_eta, FQF's two state dicts): the
    analysis scripts say how to convert one, and scripts/migrate_models.py makes it load with the same Q-values as the
    shipped model it was (the same weights, converted so in the repository)."""
    migrate = load_script("scripts/migrate_models.py")
    for algo in ("iqn", "fqf"):
        old = tmp_path / f"{algo}.pt"
        shutil.copy(DATA_DIR / f"{algo}_saved_before_issue_47.pt", old)
        with pytest.raises(SystemExit, match=f"convert it with: python scripts/migrate_models.py {old}"):
            common.load_saved_model(old)
        assert migrate.main(migrate.Args(models=[str(old)])) == 0
        assert f"{old}: converted" in capsys.readouterr().out
        model, saved = common.load_saved_model(old)
        shipped, shipped_saved = common.load_saved_model(REPO / "models" / f"pump_start_up_{algo}.pt")
        assert saved["args"] == shipped_saved["args"] and saved["args"]["risk"] == "neutral"
        obs = torch.rand(4, saved["obs_dim"], generator=torch.Generator().manual_seed(0))
        assert torch.equal(model.q_values(obs), shipped.q_values(obs)), algo
        migrate.main(migrate.Args(models=[str(old)]))
        assert "already in today's form" in capsys.readouterr().out


def test_unknown_or_unfitting_environments(trained, tmp_path):
    with pytest.raises(SystemExit, match="unknown environment id 'BlowOut-v9'.*BlowOut-v0"):
        rollout.main(rollout.Args(model=str(trained["qrdqn"]), env_id="BlowOut-v9", out_dir=str(tmp_path)))
    with pytest.raises(SystemExit, match="takes 3 observations and gives 2 actions, but PumpStartUp-v0"):
        rollout.main(rollout.Args(model=str(trained["qrdqn"]), env_id="PumpStartUp-v0", out_dir=str(tmp_path)))
    with pytest.raises(SystemExit, match="no parameter 'w_strat'.*'w_start'"):
        distributions.main(distributions.Args(model=str(trained["qrdqn"]), parameter="w_strat", out_dir=str(tmp_path)))
    with pytest.raises(SystemExit, match="PumpStartUp-v0 has no w_max"):
        distributions.main(distributions.Args(model=str(trained["pump"]), out_dir=str(tmp_path)))


def test_missing_matplotlib_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes `import matplotlib` fail
    with pytest.raises(SystemExit, match=r'pip install -e "\.\[analysis\]"'):
        common.pyplot()


def test_the_command_lines_parse():
    assert tyro.cli(rollout.Args, args=["--model", "m.pt", "--parameters", "w_start", "0.3"]).parameters == {"w_start": 0.3}
    args = tyro.cli(distributions.Args, args=["--model", "m.pt", "--previous-action", "None", "--pair", "0.2", "0.9"])
    assert args.previous_action is None and args.pair == (0.2, 0.9)
    assert tyro.cli(learnt_vs_true.Args, args=["--model", "m.pt", "--level", "0.8"]).level == 0.8
    assert tyro.cli(reproduce.Args, args=["--algos", "qrdqn", "iqn", "--jobs", "3"]).algos == ("qrdqn", "iqn")
