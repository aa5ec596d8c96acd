"""scripts/benchmarks/benchmark_blow_out_plants.py on a tiny real QR-DQN run that sees the plant's
parameters: each plant's ratio is the model's greedy return over that plant's best schedule."""

import json

import pytest

from algo_contract import run_script
from conftest import load_script

plants = load_script("scripts/benchmarks/benchmark_blow_out_plants.py")
best_schedule = load_script("scripts/best_schedule.py")
evaluate_policy = load_script("scripts/evaluate_policy.py")


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("train")
    flags = ["--env-id", "BlowOutStochastic-v0", "--env-kwargs", "observe_parameters", "True", "--total-timesteps", "400"]
    flags += ["--learning-starts", "100", "--batch-size", "16", "--save-model", "--eval-episodes", "1", "--eval-interval", "0"]
    result = run_script("qrdqn", folder, *flags)
    assert result.returncode == 0, result.stderr[-3000:]
    (path,) = (folder / "runs").glob("*/qrdqn.pt")
    return str(path)


def test_each_plant_is_judged_against_its_own_best_schedule(model, tmp_path):
    args = plants.Args(models=(model,), episodes=3, seed=10_000, max_switches=1, jobs=2, out_dir=str(tmp_path))
    rows = plants.main(args)
    assert [row["seed"] for row in rows] == [10_000, 10_001, 10_002]
    searched = best_schedule.main(best_schedule.Args(env_id="BlowOutStochastic-v0", seeds=[10_001], max_switches=1))
    assert rows[1]["best_return"] == pytest.approx(searched[0].best_return)
    greedy = evaluate_policy.main(evaluate_policy.Args(model=model, env_id="BlowOutStochastic-v0", episodes=3, seed=10_000))
    assert [row["return"] for row in rows] == pytest.approx(greedy["returns"])
    assert [row["ratio"] for row in rows] == pytest.approx([row["return"] / row["best_return"] for row in rows])
    assert (tmp_path / "plants.csv").read_text().count("\n") == 4

    # a second call reuses the plants searched with the same settings, and searches only the new ones
    saved = tmp_path / "best_schedules.json"
    saved.write_text(saved.read_text().replace(str(rows[0]["best_return"]), "1000.0", 1))
    assert plants.main(args)[0]["best_return"] == 1000.0
    more = plants.main(plants.Args(models=(model,), episodes=4, max_switches=1, out_dir=str(tmp_path)))
    assert more[0]["best_return"] == 1000.0 and more[2]["best_return"] == pytest.approx(rows[2]["best_return"])
    assert [plant["seed"] for plant in json.loads(saved.read_text())["plants"]] == [10_000, 10_001, 10_002, 10_003]
    # other settings search every plant again
    again = plants.main(plants.Args(models=(model,), episodes=1, max_switches=0, out_dir=str(tmp_path)))
    assert again[0]["best_return"] != 1000.0 and json.loads(saved.read_text())["max_switches"] == 0


@pytest.mark.parametrize(
    "args, message",
    [
        (dict(), "give --models"),
        (dict(models=("no/such/model.pt",)), "no such file"),
    ],
)
def test_bad_input_stops_with_a_message(args, message, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        plants.main(plants.Args(out_dir=str(tmp_path), **args))
    assert message in str(exit_info.value.code)
