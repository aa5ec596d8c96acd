"""The exhaustive schedule search that gives the reference return of BlowOut-v0."""

import itertools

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
    result = best_schedule.main(best_schedule.Args(max_switches=2, json_out=str(tmp_path / "b.json")))
    assert best_schedule.intervals(result.schedule) == [(0, 40)]
    assert result.best_return == pytest.approx(97.38, abs=0.01)
    assert (tmp_path / "b.json").read_text().count("open_intervals") == 1
