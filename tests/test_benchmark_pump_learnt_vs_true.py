"""scripts/benchmarks/benchmark_pump_learnt_vs_true.py: the recipe on the Markov pump plant, each run's learnt return
distribution beside the Monte-Carlo truth at the start and later, on the start's scale."""

import csv
import json

import pytest
import torch

from conftest import load_script


def test_a_tiny_run_on_the_noisy_plant_gets_one_row_on_the_start_scale(tmp_path):
    benchmark = load_script("scripts/benchmarks/benchmark_pump_learnt_vs_true.py")
    tiny = "--total-timesteps 1100 --learning-starts 100 --eval-interval 500 --eval-episodes 2 --demo-episodes 1"
    args = benchmark.Args(
        algos=["qrdqn"], seeds=[1], variant="tiny", extra_flags=tiny, episodes=4, state_after=3.0, eval_episodes=2,
        jobs=1, out_dir=str(tmp_path),
    )  # fmt: skip
    benchmark.main(args)
    (row,) = csv.DictReader(open(tmp_path / "pump_learnt_vs_true.csv"))
    (controller,) = csv.DictReader(open(tmp_path / "pump_start_up.csv"))
    assert (row["algo"], row["seed"], row["variant"]) == ("qrdqn", "1", "tiny")
    assert (controller["algo"], controller["final_done"]) == ("qrdqn", row["final_done"])
    model = tmp_path / "models" / "qrdqn_tiny_seed1.pt"
    assert model.read_bytes() == (tmp_path / controller["model"]).read_bytes()
    assert torch.load(model, weights_only=False)["args"]["env_id"] == "PumpStartUpNoisy-v0"
    start = json.loads((tmp_path / "json" / "qrdqn_tiny_seed1_start.json").read_text())
    later = json.loads((tmp_path / "json" / "qrdqn_tiny_seed1_after_3s.json").read_text())
    assert later["state_after"] == pytest.approx(3.0, abs=0.6)  # whole decisions of 0.6 s
    assert float(row["true_range"]) == pytest.approx(start["range"])
    assert float(row["start_w1_over_range"]) == pytest.approx(start["w1"] / start["range"])
    assert float(row["later_w1_over_start_range"]) == pytest.approx(later["w1"] / start["range"])
    assert float(row["later_learnt_mean"]) == pytest.approx(later["learnt"]["mean"])
    worst = max(float(row["start_w1_over_range"]), float(row["later_w1_over_start_range"]))
    assert row["w1_goal_met"] == str(worst <= 0.05)


def test_an_unknown_script_is_refused_before_any_run(tmp_path):
    benchmark = load_script("scripts/benchmarks/benchmark_pump_learnt_vs_true.py")
    with pytest.raises(SystemExit, match="unknown --algos"):
        benchmark.main(benchmark.Args(algos=["dqn"], out_dir=str(tmp_path)))
