"""scripts/benchmarks/profile_recipe_run.py on a short real recipe run of QR-DQN on the pump start-up FMU."""

import json

import pytest

from conftest import load_script

profile = load_script("scripts/benchmarks/profile_recipe_run.py")


def test_the_clocks_split_the_whole_run_and_the_floor_lies_below_it(tmp_path, capsys):
    out = tmp_path / "profile.json"
    flags = "--demo-episodes 1 --eval-interval 1000 --eval-episodes 1"
    profile.main(profile.Args(algos=("qrdqn",), decisions=2_000, jobs=1, extra_flags=flags, json_out=str(out)))
    (result,) = json.loads(out.read_text())["results"]
    seconds = result["seconds"]
    assert set(seconds) == set(profile.CATEGORIES) and min(seconds.values()) >= 0
    # every second of the run is in one category (the clock also holds the flags' parsing before the run)
    assert sum(seconds.values()) == pytest.approx(result["wall_s"], rel=0.05, abs=0.3)
    assert seconds["updates"] > 0 and seconds["fmu"] > 0 and seconds["evaluation"] > 0 and seconds["acting"] > 0
    assert result["updates"] == len(range(1_004, 2_000, 4))  # the recipe's: past decision 1,000, every 4th
    assert 0 < result["floor_min"] < result["full_run_min"]
    printed = capsys.readouterr().out
    assert "| qrdqn |" in printed and "floor (min)" in printed


def test_bad_arguments_stop_with_a_message():
    with pytest.raises(SystemExit, match="--decisions must be >= 2000"):
        profile.main(profile.Args(decisions=100))
