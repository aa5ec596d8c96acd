"""scripts/benchmarks/benchmark_risk.py on tiny real IQN and FQF runs: the table, the files, the comparison
with the neutral run, and a second call that evaluates the saved models without training them again."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import load_script

REPO = Path(__file__).resolve().parents[1]

risk = load_script("scripts/benchmarks/benchmark_risk.py")
evaluate_policy = load_script("scripts/evaluate_policy.py")

TINY = dict(seeds=(1,), total_timesteps=1500, extra_flags="--learning-starts 500 --eval-episodes 1", episodes=20)


def test_risk_benchmark_trains_evaluates_and_reuses_its_models(tmp_path, capsys):
    args = risk.Args(risks=("neutral", "cvar:0.1"), out_dir=str(tmp_path), **TINY)
    rows = risk.main(args)
    assert [(row["risk"], row["seed"]) for row in rows] == [
        ("neutral", 1),
        ("cvar:0.1", 1),
        ("neutral", "all"),
        ("cvar:0.1", "all"),
    ]
    header, *lines = (tmp_path / "risk_returns.csv").read_text().splitlines()
    assert header == "risk,seed,episode,return,done,trip,time" and len(lines) == 40
    returns = np.array([float(line.split(",")[3]) for line in lines[:20]])
    # a blow-out runs to its time limit: truncated, neither done nor a trip
    assert all(line.split(",")[4:6] == ["False", "False"] for line in lines)
    assert all(row["truncated"] == row["episodes"] and row["done"] == 0 for row in rows)
    assert rows[0]["cvar_0.05"] == pytest.approx(returns.min())  # the worst 5 % of 20 episodes is one
    assert (tmp_path / "risk.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| cvar:0.1 | all |" in capsys.readouterr().out
    assert rows[0]["mean_cost_pct"] == 0 and rows[0]["cvar_gain"] == 0
    assert rows[1]["mean_cost_pct"] == pytest.approx(100 * (rows[0]["mean"] - rows[1]["mean"]) / abs(rows[0]["mean"]))
    assert rows[1]["cvar_gain"] == pytest.approx(rows[1]["cvar_0.05"] - rows[0]["cvar_0.05"])
    assert sorted(p.name for p in tmp_path.glob("*.pt")) == ["cvar_0.1__seed1.pt", "neutral__seed1.pt"]
    assert [row["model"] for row in rows[:2]] == [str(tmp_path / "neutral__seed1.pt"), str(tmp_path / "cvar_0.1__seed1.pt")]
    # the models alone, elsewhere, are evaluated without training again
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    for model in tmp_path.glob("*.pt"):
        model.rename(shipped / model.name)
    again = risk.main(
        risk.Args(risks=("neutral", "cvar:0.1"), out_dir=str(tmp_path / "again"), models_dir=str(shipped), **TINY)
    )
    assert not (tmp_path / "again/neutral__seed1").exists()
    assert [row["mean"] for row in again] == [row["mean"] for row in rows]


def test_on_the_pump_start_up_the_table_counts_the_trips_as_evaluate_policy_does(tmp_path):
    """The shipped pump IQN model (BENCHMARKS.md §6) as the neutral run, on the Markov pump variant."""
    models = tmp_path / "models"
    models.mkdir()
    shutil.copyfile(REPO / "models" / "pump_start_up_iqn.pt", models / "neutral__seed1.pt")
    (row, _) = risk.main(
        risk.Args(
            env_id="PumpStartUpNoisy-v0",
            risks=("neutral",),
            seeds=(1,),
            episodes=3,
            out_dir=str(tmp_path),
            models_dir=str(models),
        )
    )
    judged = evaluate_policy.main(
        evaluate_policy.Args(model=str(models / "neutral__seed1.pt"), episodes=3, seed=100_000, env_id="PumpStartUpNoisy-v0")
    )
    assert row["trips"] == judged["trips"] and row["mean"] == pytest.approx(np.mean(judged["returns"]))
    assert row["done"] == judged["done"] and row["time_mean"] == pytest.approx(judged["time_mean"])
    assert row["truncated"] == judged["truncated"]
    worst = int(np.argmin(judged["returns"]))  # the worst 5 % of 3 episodes is one
    assert row["tail_trips"] == judged["trip_flags"][worst] and row["tail_not_done"] == (not judged["done_flags"][worst])
    assert row["tail_time_mean"] == pytest.approx(judged["times"][worst])
    assert not (tmp_path / "neutral__seed1").exists()  # evaluated, not trained


def test_fqf_trains_with_the_measure_and_its_table_has_no_neutral_to_compare_with(tmp_path):
    args = risk.Args(algo="fqf", risks=("wang:-0.75",), out_dir=str(tmp_path), **TINY)
    (row, pooled) = risk.main(args)
    assert (row["risk"], pooled["seed"]) == ("wang:-0.75", "all") and row["mean"] == pooled["mean"]
    assert row["mean_cost_pct"] == "" and row["cvar_gain"] == ""
    assert (tmp_path / "wang_-0.75__seed1/runs").is_dir() and (tmp_path / "wang_-0.75__seed1.pt").is_file()
    saved = torch.load(tmp_path / "wang_-0.75__seed1.pt", weights_only=False)
    assert saved["args"]["risk"] == "wang:-0.75"  # what the script's --risk took, saved with the model


def test_a_risk_measure_must_be_known(tmp_path):
    with pytest.raises(SystemExit, match="the measure must be one of neutral, cvar, wang, cpw, pow"):
        risk.main(risk.Args(risks=("cvaR:0.1",), out_dir=str(tmp_path), **TINY))
    with pytest.raises(SystemExit, match="'x' after the colon is not a number"):
        risk.main(risk.Args(risks=("cvar:x",), out_dir=str(tmp_path), **TINY))
