"""Tests of scripts/evaluate_policy.py: the expert's start-up, a trained model, the JSON, bad input."""

import json
from pathlib import Path

import gymnasium as gym
import pytest

from algo_contract import run_script
from conftest import load_script

evaluate_policy = load_script("scripts/evaluate_policy.py")


def test_the_expert_finishes_the_start_up_in_82_4_s_without_a_trip(tmp_path, capsys):
    out = tmp_path / "expert.json"
    summary = evaluate_policy.main(
        evaluate_policy.Args(expert=True, env_id="PumpStartUp-v0", episodes=2, seed=0, json=str(out))
    )
    assert summary["done"] == 2 and summary["trips"] == 0
    assert summary["time_mean"] == pytest.approx(82.4) and summary["time_p95"] == pytest.approx(82.4)
    assert summary["air_max"] == pytest.approx(0.0365, abs=5e-4)
    assert summary["return_mean"] == pytest.approx(-107.0, abs=0.05)
    written = json.loads(out.read_text())
    assert written["returns"] == pytest.approx(summary["returns"])
    assert set(written) >= {
        "episodes",
        "done",
        "trips",
        "time_mean",
        "time_p95",
        "air_max",
        "return_mean",
        "return_p05",
        "returns",
        "times",
        "done_flags",
        "trip_flags",
        "truncated",
        "truncated_flags",
    }
    assert written["done_flags"] == [True, True] and written["trip_flags"] == [False, False]
    printed = capsys.readouterr().out
    assert "episode 1 (seed 1): return -107.03, done at t = 82.4 s" in printed
    assert "2 episodes: done 2, trips 0, time to done mean 82.4 s" in printed
    assert "truncated at the time limit 0," in printed and written["truncated_flags"] == [False, False]


def test_a_trained_blow_out_model_reports_steps_in_the_band(tmp_path):
    result = run_script(
        "qrdqn",
        tmp_path,
        "--env-id",
        "BlowOut-v0",
        "--total-timesteps",
        "300",
        "--learning-starts",
        "100",
        "--batch-size",
        "16",
        "--buffer-size",
        "300",
        "--action-repeat",
        "2",
        "--save-model",
        "--eval-episodes",
        "1",
        "--eval-interval",
        "0",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    (model,) = (tmp_path / "runs").glob("*/qrdqn.pt")
    summary = evaluate_policy.main(evaluate_policy.Args(model=str(model), episodes=2, seed=5))
    # the blow-out has no end of its own: each episode is cut off at the time limit, not done
    assert summary["episodes"] == summary["truncated"] == 2 and summary["done"] == 0 and summary["trips"] == 0
    assert summary["times"] == pytest.approx([120.0, 120.0])  # each action held 2 s, the whole 120 s
    assert summary["time_mean"] is None and summary["truncated_flags"] == [True, True]
    assert all(0 <= n <= 60 for n in summary["steps_in_band"])
    assert summary["air_max"] is None


def test_episodes_cut_off_at_the_time_limit_are_counted_as_truncated_not_done(capsys):
    """The blow-out runs to its 120-step time limit (a truncation: the task has no end of its own), which the
    summary counts apart and calls no done episode; with max_time the same 120 s end in a terminal state, done."""
    env = gym.make("BlowOut-v0")
    results = [evaluate_policy.run_episode(env, lambda obs: 0, seed) for seed in (0, 1)]
    env.close()
    assert [(r.done, r.trip, r.truncated, r.end) for r in results] == [(False, False, True, "truncated at the time limit")] * 2
    summary = evaluate_policy.summarize(results, blow_out=True)
    assert (summary["done"], summary["truncated"], summary["time_mean"], summary["time_p95"]) == (0, 2, None, None)
    assert summary["truncated_flags"] == [True, True] and summary["times"] == pytest.approx([120.0, 120.0])
    line = evaluate_policy.describe(summary, blow_out=True)
    assert line.startswith("2 episodes: done 0, trips 0, time to done mean - (p95 -), truncated at the time limit 2,")
    finite = gym.make("BlowOut-v0", max_time=120.0)
    (result,) = [evaluate_policy.run_episode(finite, lambda obs: 0, 0)]
    finite.close()
    assert (result.done, result.truncated, result.end) == (True, False, "terminated")
    summary = evaluate_policy.summarize([result], blow_out=True)
    assert (summary["done"], summary["truncated"], summary["time_mean"]) == (1, 0, pytest.approx(120.0))


@pytest.mark.parametrize(
    "args, message",
    [
        (dict(), "give either --model PATH or --expert"),
        (dict(expert=True, model="x.pt"), "give either --model PATH or --expert"),
        (dict(expert=True, env_id="BlowOut-v0"), "--expert needs an environment with an expert policy"),
        (dict(expert=True, env_id="PumpStartUp-v9"), "unknown environment id 'PumpStartUp-v9'"),
        (dict(model="no/such/model.pt"), "does not exist"),
        (dict(expert=True, episodes=0), "--episodes must be at least 1"),
        (dict(expert=True, json="no/such/folder/out.json"), "its folder does not exist"),
    ],
)
def test_bad_input_stops_with_a_message(args, message):
    with pytest.raises(SystemExit) as exit_info:
        evaluate_policy.main(evaluate_policy.Args(**args))
    assert message in str(exit_info.value.code)


@pytest.mark.parametrize("algo", ["c51", "os_c51", "qrdqn", "iqn", "fqf"])
def test_a_shipped_start_up_loads_and_finishes_a_deterministic_episode_without_a_trip(algo):
    model = Path(__file__).resolve().parents[1] / "models" / f"pump_start_up_{algo}.pt"
    summary = evaluate_policy.main(evaluate_policy.Args(model=str(model), env_id="PumpStartUp-v0", episodes=1))
    assert summary["done"] == 1 and summary["trips"] == 0
    assert summary["time_mean"] < 82.4  # faster than the expert
    assert summary["air_max"] <= 0.040
