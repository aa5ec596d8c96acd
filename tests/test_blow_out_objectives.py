"""scripts/benchmarks/blow_out_objectives.py: the 120 s return prefers the single deep blow, holding the
level for ever (what bootstrapping through the time limit learns) a shallow blow and top-ups."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from conftest import load_script

REPO = Path(__file__).resolve().parents[1]

objectives = load_script("scripts/benchmarks/blow_out_objectives.py")


def test_the_objectives_rank_the_deep_and_the_shallow_blow_apart(capsys):
    args = objectives.Args(gammas=(0.99,), horizon=600, lows=(0.15, 0.30, 0.12), highs=(0.39, 0.40, 0.01))
    best = objectives.main(args)
    assert best["120 s"]["low"] == pytest.approx(0.15) and best["120 s"]["120 s"] == pytest.approx(97.38, abs=0.01)
    assert best["120 s, γ 0.99"]["low"] == pytest.approx(0.15)
    assert best["hold, γ 0.99"]["low"] == pytest.approx(0.27)
    assert best["hold, γ 0.99"]["120 s"] == pytest.approx(95.58, abs=0.01)
    out = capsys.readouterr().out
    assert "the best schedule: open [0, 40), 97.38" in out
    # only the blows closing at 40 and 41 s end within 1 % of the best: a second early, the level ends above the band
    single_blows = dict(re.findall(r"open \[0, (\d+)\): ([\d.]+), lowest", out))
    assert [int(c) for c, value in single_blows.items() if float(value) >= 96.41] == [40, 41]
    assert float(single_blows["39"]) == pytest.approx(94.79, abs=0.01)


def test_a_model_s_episode_is_taken_apart_term_by_term(capsys):
    args = objectives.Args(gammas=(0.99,), horizon=120, lows=(0.15, 0.16, 0.01), highs=(0.39, 0.40, 0.01))
    objectives.main(objectives.Args(**{**vars(args), "models": (str(REPO / "models" / "blow_out_qrdqn.pt"),)}))
    line = capsys.readouterr().out.splitlines()[-1]
    assert "open [0, 23), [57, 69), [103, 118), 92.18" in line and "switch -4.80 (-3.20)" in line


def test_the_open_intervals_are_in_seconds_where_a_decision_holds_several_steps(tmp_path, capsys):
    saved = torch.load(REPO / "models" / "blow_out_qrdqn.pt", weights_only=False)
    saved["args"]["action_repeat"] = 4  # the same network, deciding every 4 s
    torch.save(saved, tmp_path / "repeat_4.pt")
    args = objectives.Args(gammas=(0.99,), horizon=120, lows=(0.15, 0.16, 0.01), highs=(0.39, 0.40, 0.01))
    objectives.main(objectives.Args(**{**vars(args), "models": (str(tmp_path / "repeat_4.pt"),)}))
    bounds = [
        int(bound) for pair in re.findall(r"\[(\d+), (\d+)\)", capsys.readouterr().out.splitlines()[-1]) for bound in pair
    ]
    assert bounds and all(bound % 4 == 0 for bound in bounds) and max(bounds) > 30


def test_bad_input_stops_with_a_message():
    with pytest.raises(SystemExit, match="--horizon must be at least 120"):
        objectives.main(objectives.Args(horizon=60))


def test_a_time_observing_model_s_action_values_stand_beside_the_true_ones(tmp_path, capsys):
    flags = "--env-kwargs max_time 120 --gamma 1.0 --total-timesteps 1500 --learning-starts 500 --buffer-size 1500"
    flags += " --batch-size 32 --eval-interval 0 --eval-episodes 1 --save-model"
    run = subprocess.run(
        [sys.executable, str(REPO / "algos" / "qrdqn.py"), *flags.split()],
        cwd=tmp_path,
        env=dict(os.environ, OMP_NUM_THREADS="1"),
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    (model,) = tmp_path.glob("runs/*/qrdqn.pt")
    args = objectives.Args(gammas=(1.0,), horizon=120, lows=(0.15, 0.16, 0.01), highs=(0.39, 0.40, 0.01))
    objectives.main(objectives.Args(**{**vars(args), "models": (str(model),), "action_values": 30}))
    rows = {int(line.split()[0]): [float(v) for v in line.split()[1:]] for line in capsys.readouterr().out.splitlines()[-8:]}
    assert sorted(rows) == [0, 30, 37, 38, 39, 40, 60, 90]
    # true values: the best schedule's return from the start; a closed valve holds the level in the band to the end
    assert rows[0][4] == pytest.approx(97.38, abs=0.01)
    assert rows[60][2] == pytest.approx(60.0) and rows[90][2] == pytest.approx(30.0)
    assert rows[39][6] == pytest.approx(1.0, abs=0.01) and rows[40][6] == pytest.approx(-0.2, abs=0.01)


def test_action_values_need_a_model_that_observes_the_time():
    args = objectives.Args(gammas=(0.99,), horizon=120, lows=(0.15, 0.16, 0.01), highs=(0.39, 0.40, 0.01))
    with pytest.raises(SystemExit, match="--action-values needs a model trained with --env-kwargs max_time 120"):
        objectives.main(
            objectives.Args(**{**vars(args), "models": (str(REPO / "models" / "blow_out_qrdqn.pt"),), "action_values": 10})
        )
