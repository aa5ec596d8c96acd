"""The exhaustive schedule search that gives the reference return of BlowOut-v0."""

import itertools
import json

import gymnasium as gym
import pytest

from conftest import load_script

best_schedule = load_script("scripts/best_schedule.py")


@pytest.mark.parametrize("horizon, k", [(6, 0), (6, 1), (7, 2), (8, 3)])
def test_counts_the_schedules_it_covers(horizon, k):
    def switches(s):
        return sum(a != b for a, b in zip((0,) + s, s))

    brute = sum(switches(s) <= k for s in itertools.product((0, 1), repeat=horizon))
    assert best_schedule.count_schedules(horizon, k) == brute


def test_finds_the_single_blow_with_two_switches(tmp_path):
    (result,) = best_schedule.main(best_schedule.Args(max_switches=2, json_out=str(tmp_path / "b.json")))
    assert best_schedule.open_intervals(result.schedule) == [(0, 40)]
    assert result.best_return == pytest.approx(97.38, abs=0.01)
    assert (tmp_path / "b.json").read_text().count("open_intervals") == 1


def test_each_seed_of_a_stochastic_id_is_a_plant_of_its_own(tmp_path):
    args = best_schedule.Args(
        env_id="BlowOutStochastic-v0", seeds=[10000, 10001], max_switches=1, json_out=str(tmp_path / "p.json")
    )
    results = best_schedule.main(args)
    assert [result.seed for result in results] == [10000, 10001]
    assert results[0].best_return != results[1].best_return
    env = gym.make("BlowOutStochastic-v0")
    for result in results:  # replayed on the plant of its seed, the schedule earns what the search says
        env.reset(seed=result.seed)
        replayed = sum(env.step(action)[1] for action in result.schedule)
        assert replayed == pytest.approx(result.best_return, abs=1e-9)
    env.close()
    plants = json.loads((tmp_path / "p.json").read_text())["plants"]
    assert [plant["seed"] for plant in plants] == [10000, 10001]


def test_seeding_with_the_best_of_fewer_switches_finds_the_same_best():
    env = gym.make("BlowOutStochastic-v0").unwrapped
    plain = best_schedule.search(env, 120, 2, seed=10_002)
    deepening = best_schedule.deepening_search(env, 120, 2, seed=10_002)
    env.close()
    assert deepening.best_return == plain.best_return and deepening.schedule == plain.schedule
