"""Tests of scripts/tail_anatomy.py on the real pump FMU: the phases and the hold's timer of the
expert's and a shipped model's start-ups, the held opening of --hold-opening, bad input."""

import csv

import pytest

from conftest import TESTS_DIR, load_script

evaluate_policy = load_script("scripts/evaluate_policy.py")
tail_anatomy = load_script("scripts/tail_anatomy.py")

REPO = TESTS_DIR.parent
SHIPPED_QRDQN = str(REPO / "models" / "pump_start_up_qrdqn.pt")
HOLD = 15.0  # s at the target flow that end a start-up (the FMU's t_done)


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_experts_phases_come_in_order_and_its_final_hold_is_the_last_15_s(tmp_path):
    (episode,) = tail_anatomy.main(
        tail_anatomy.Args(expert=True, env_id="PumpStartUp-v0", episodes=1, seed=0, out_dir=str(tmp_path))
    )
    assert episode.end == "done" and episode.time == pytest.approx(82.4)
    assert episode.episode_return == pytest.approx(-107.03, abs=0.005)  # evaluate_policy's, on the same plant
    assert 0 < episode.blown_out < episode.synced < episode.ball_valve_open < episode.first_at_target
    assert episode.final_hold_start == pytest.approx(episode.time - HOLD, abs=0.2 + 1e-9)
    assert episode.ball_valve_switches == 1 and episode.air_valve_switches == 2
    (row,) = read_rows(tmp_path / "tail_anatomy.csv")
    assert row["end"] == "done" and float(row["time"]) == pytest.approx(82.4)


def test_a_shipped_model_steps_its_held_decisions_as_evaluate_policy_and_restarts_explain_a_late_hold(tmp_path, capsys):
    episodes = tail_anatomy.main(
        tail_anatomy.Args(model=SHIPPED_QRDQN, env_id="PumpStartUpNoisy-v0", episodes=3, seed=100_000, out_dir=str(tmp_path))
    )
    act, _, env, _ = evaluate_policy.policy_and_env(evaluate_policy.Args(model=SHIPPED_QRDQN, env_id="PumpStartUpNoisy-v0"))
    for episode in episodes:  # every 0.2 s step of the held decisions, summed as ActionRepeat sums them
        reference = evaluate_policy.run_episode(env, act, episode.seed)
        assert episode.episode_return == pytest.approx(reference.episode_return, abs=1e-6)
        assert episode.time == pytest.approx(reference.time)
        assert episode.end == "done"
        assert episode.final_hold_start == pytest.approx(episode.time - HOLD, abs=0.2 + 1e-9)
        # a final hold later than the flow's first arrival means the timer went back at least once
        assert (episode.hold_restarts > 0) == (episode.final_hold_start > episode.first_at_target + 1e-6)
    env.close()
    assert {e.hold_restarts > 0 for e in episodes} == {True, False}  # these plants show both kinds of start-up
    openings = read_rows(tmp_path / "tail_openings.csv")
    assert sum(int(r["restarts"]) for r in openings) == sum(e.hold_restarts for e in episodes)
    assert "worst 1" in capsys.readouterr().out


def test_a_flow_that_leaves_the_band_in_the_step_the_start_up_is_done_is_no_restart(tmp_path):
    # on this plant the timer reaches 15 s and falls back to 0 within the last 0.2 s step
    model = str(REPO / "benchmarks" / "risk" / "pump_iqn_cut" / "models" / "neutral__seed1.pt")
    (episode,) = tail_anatomy.main(tail_anatomy.Args(model=model, episodes=1, seed=100_446, out_dir=str(tmp_path)))
    assert episode.end == "done" and episode.time == pytest.approx(67.2)
    assert episode.final_hold_start == pytest.approx(episode.time - HOLD, abs=0.2 + 1e-9)
    assert episode.hold_restarts == 2


def test_hold_opening_holds_the_vanes_there_from_the_first_arrival_at_the_target(tmp_path):
    episodes = tail_anatomy.main(
        tail_anatomy.Args(
            model=SHIPPED_QRDQN,
            env_id="PumpStartUpNoisy-v0",
            episodes=2,
            seed=100_000,
            hold_opening=0.011,
            out_dir=str(tmp_path),
        )
    )
    assert all(e.end == "done" for e in episodes)
    seconds = {float(r["opening_mm"]): float(r["seconds_at_target"]) for r in read_rows(tmp_path / "tail_openings.csv")}
    # one step of 0.2 mm (v_gv 1 mm/s for 0.2 s) from where the flow first arrived, then there
    assert max(seconds, key=seconds.get) == pytest.approx(11.0)
    assert seconds[11.0] > 0.9 * sum(seconds.values())


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"tail": 0.0}, "--tail (0.0) is a share of the episodes"),
        ({"episodes": 0}, "--episodes must be at least 1"),
        ({"hold_opening": 0.5}, "--hold-opening (0.5) must lie in [0, 0.02] m"),
        ({"model": str(REPO / "models" / "blow_out_qrdqn.pt")}, "is not on a pump start-up id"),
        ({"model": "no/such/model.pt"}, "does not exist"),
    ],
)
def test_bad_input_is_refused_with_a_message(overrides, message, tmp_path, capsys):
    args = {"model": SHIPPED_QRDQN, "episodes": 1, "out_dir": str(tmp_path), **overrides}
    with pytest.raises(SystemExit) as exit_info:
        tail_anatomy.main(tail_anatomy.Args(**args))
    assert message in str(exit_info.value)
