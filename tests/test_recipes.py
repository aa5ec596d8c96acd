"""Recipes (envs/recipes.py): one TOML file of tuned flags that every algos/ script trains from, under the command
line's own flags; the pump start-up's recipe file and the benchmark that runs it."""

import csv
from pathlib import Path

import numpy as np
import pytest

from analysis_common import import_script
from conftest import load_script
from envs.recipes import recipe_flags, recipe_words

ROOT = Path(__file__).resolve().parents[1]
PUMP_RECIPE = ROOT / "recipes" / "pump_start_up.toml"
SCRIPTS = ["c51", "os_c51", "qrdqn", "iqn", "fqf"]


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_pump_recipe_turns_into_flags_every_script_accepts(script):
    module = load_script(f"algos/{script}.py")
    args = module.parse_args(["--recipe", str(PUMP_RECIPE)])
    module.check_args(args)  # no flag value the script refuses
    for name, value in recipe_flags(PUMP_RECIPE, script).items():
        assert getattr(args, name) == value, name
    assert args.env_id == "PumpStartUpStochastic-v0" and args.env_kwargs == {"observe_flow_error": True}
    assert args.recipe == str(PUMP_RECIPE)


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_command_line_overrides_the_recipe(script):
    module = load_script(f"algos/{script}.py")
    args = module.parse_args(
        ["--seed", "7", "--recipe", str(PUMP_RECIPE), "--learning-rate", "1e-4", "--env-kwargs", "--no-save-model"]
    )
    gamma = recipe_flags(PUMP_RECIPE, script)["gamma"]  # the recipe's common part, which no script's table overrides
    assert (args.seed, args.learning_rate, args.env_kwargs, args.gamma) == (7, 1e-4, {}, gamma)
    assert gamma == 0.998


def test_each_script_gets_its_own_table(tmp_path):
    recipe = tmp_path / "recipe.toml"
    recipe.write_text("gamma = 0.9\ncuda = false\n[qrdqn]\nn_quantiles = 7\ngamma = 0.8\n[iqn]\nnum_tau_samples = 8\n")
    assert recipe_flags(recipe, "qrdqn") == {"gamma": 0.8, "cuda": False, "n_quantiles": 7}
    assert recipe_flags(recipe, "iqn") == {"gamma": 0.9, "cuda": False, "num_tau_samples": 8}
    qrdqn = load_script("algos/qrdqn.py")
    assert recipe_words(recipe, "qrdqn", qrdqn.Args) == ["--gamma", "0.8", "--no-cuda", "--n-quantiles", "7"]


def copy_of_c51(folder: Path, name: str, table: str = "c51"):
    """algos/c51.py saved as `name`.py in `folder`, as a user copies it to tweak it (its RECIPE_TABLE set to
    `table`), imported as a module of its own."""
    source = (ROOT / "algos" / "c51.py").read_text()
    assert source.count('RECIPE_TABLE = "c51"') == 1
    path = folder / f"{name}.py"
    path.write_text(source.replace('RECIPE_TABLE = "c51"', f"RECIPE_TABLE = {table!r}"))
    return import_script(path, name=f"_test_recipes_{name}_{table}")


def test_a_copy_of_c51_saved_under_another_name_reads_the_c51_table(tmp_path, capsys):
    copy = copy_of_c51(tmp_path, "c51_dueling")
    args = copy.parse_args(["--recipe", str(PUMP_RECIPE)])
    copy.check_args(args)
    assert args.exp_name == "c51_dueling"  # the copy's own name, and the original's table
    assert (args.v_min, args.v_max, args.demo_batch_share, args.demo_n_step) == (-400.0, 0.0, 0.25, 1)
    for name, value in recipe_flags(PUMP_RECIPE, "c51").items():
        assert getattr(args, name) == value, name
    assert "note:" not in capsys.readouterr().out


def test_a_script_whose_table_the_recipe_lacks_gets_the_shared_flags_and_a_note_that_says_so(tmp_path, capsys):
    copy = copy_of_c51(tmp_path, "c51_dueling", table="c51_dueling")
    args = copy.parse_args(["--recipe", str(PUMP_RECIPE)])
    (note,) = capsys.readouterr().out.splitlines()
    assert note.startswith(f"note: --recipe {PUMP_RECIPE} has no [c51_dueling] table, so only its shared flags apply")
    assert args.gamma == 0.998 and args.env_id == "PumpStartUpStochastic-v0" and args.n_step_cut == "exploration"
    assert (args.v_min, args.demo_batch_share, args.demo_n_step) == (None, None, None)  # none of [c51]'s, nor another's
    assert args.demo_margin == 0.0  # [os_c51], [iqn] and [fqf] hold a margin


def test_a_recipe_table_of_a_copy_is_no_shared_flag_of_the_others(tmp_path, capsys):
    recipe = tmp_path / "recipe.toml"
    recipe.write_text("gamma = 0.9\nenv_kwargs = {w3 = 0.5}\n[c51]\nv_min = -1.0\n[c51_dueling]\nv_min = -2.0\n")
    assert recipe_flags(recipe, "c51") == {"gamma": 0.9, "env_kwargs": {"w3": 0.5}, "v_min": -1.0}
    assert recipe_flags(recipe, "c51_dueling") == {"gamma": 0.9, "env_kwargs": {"w3": 0.5}, "v_min": -2.0}
    assert recipe_flags(recipe, "qrdqn") == {"gamma": 0.9, "env_kwargs": {"w3": 0.5}}  # an inline table is a flag
    c51 = load_script("algos/c51.py")
    assert c51.parse_args(["--recipe", str(recipe)]).v_min == -1.0
    assert copy_of_c51(tmp_path, "c51_dueling", table="c51_dueling").parse_args(["--recipe", str(recipe)]).v_min == -2.0
    assert "note:" not in capsys.readouterr().out


def test_a_flag_no_script_has_is_named_with_the_closest_one(tmp_path):
    recipe = tmp_path / "recipe.toml"
    recipe.write_text("learning_rat = 1e-3\n")
    qrdqn = load_script("algos/qrdqn.py")
    with pytest.raises(SystemExit, match=r"'learning_rat' \(did you mean 'learning_rate'\?\) name no flag of qrdqn.py"):
        qrdqn.parse_args(["--recipe", str(recipe)])


def test_the_shipped_recipe_is_found_by_its_project_path_from_any_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # as a benchmark's run, in a folder of its own
    qrdqn = load_script("algos/qrdqn.py")
    args = qrdqn.parse_args(["--recipe", "recipes/pump_start_up.toml"])
    assert args.env_id == "PumpStartUpStochastic-v0" and args.gamma == 0.998
    with pytest.raises(SystemExit, match="--recipe recipes/nothing.toml: no such file"):
        qrdqn.parse_args(["--recipe", "recipes/nothing.toml"])


def test_a_missing_or_broken_recipe_file_is_refused_with_its_path(tmp_path):
    qrdqn = load_script("algos/qrdqn.py")
    with pytest.raises(SystemExit, match="no such file"):
        qrdqn.parse_args(["--recipe", str(tmp_path / "nothing.toml")])
    broken = tmp_path / "broken.toml"
    broken.write_text("gamma = \n")
    with pytest.raises(SystemExit, match=f"--recipe {broken} is not valid TOML"):
        qrdqn.parse_args(["--recipe", str(broken)])


def test_a_value_of_the_wrong_type_is_refused_by_the_parser(tmp_path, capsys):
    recipe = tmp_path / "recipe.toml"
    recipe.write_text('total_timesteps = "many"\n')
    qrdqn = load_script("algos/qrdqn.py")
    with pytest.raises(SystemExit) as exit_info:
        qrdqn.parse_args(["--recipe", str(recipe)])
    assert exit_info.value.code != 0
    assert "--total-timesteps" in capsys.readouterr().err


def test_the_benchmark_trains_every_run_from_the_recipe_file():
    benchmark = load_script("scripts/benchmarks/benchmark_pump_start_up.py")
    args = benchmark.Args(algos=["iqn"], seeds=[3], ablate="one-step", extra_flags="--end-e 0.02")
    flags = benchmark.flags_of("iqn", 3, args)
    assert flags == ["--recipe", str(PUMP_RECIPE), "--n-step", "1", "--end-e", "0.02", "--seed", "3", "--save-model"]
    iqn = load_script("algos/iqn.py")
    parsed = iqn.parse_args(flags)
    assert (parsed.n_step, parsed.end_e, parsed.seed, parsed.gamma) == (1, 0.02, 3, 0.998)  # the recipe's γ
    for script in SCRIPTS:  # every ablation is flags every script accepts
        module = load_script(f"algos/{script}.py")
        for ablation in benchmark.ABLATIONS:
            module.check_args(module.parse_args(benchmark.flags_of(script, 1, benchmark.Args(ablate=ablation))))
    no_demos = iqn.parse_args(benchmark.flags_of("c51", 1, benchmark.Args(ablate="no-demos")))
    assert (no_demos.demo_episodes, no_demos.demo_margin, no_demos.demo_batch_share) == (0, 0.0, None)
    no_repeat = iqn.parse_args(benchmark.flags_of("iqn", 1, benchmark.Args(ablate="no-repeat")))
    assert no_repeat.gamma**3 == pytest.approx(0.998, abs=1e-5) and no_repeat.n_step == 30  # the recipe's horizon


def test_a_tiny_benchmark_writes_one_row_per_run_and_its_curves(tmp_path):
    """Two short QR-DQN runs from the recipe, one call each: one header, the rows, the evaluations on both plants,
    and the greedy evaluations and diagnostics during training in curves.csv."""
    benchmark = load_script("scripts/benchmarks/benchmark_pump_start_up.py")
    tiny = "--total-timesteps 1100 --learning-starts 100 --eval-interval 500 --eval-episodes 2 --demo-episodes 1"
    for seed in (1, 2):
        args = benchmark.Args(
            algos=["qrdqn"], seeds=[seed], variant="tiny", extra_flags=tiny, eval_episodes=2, jobs=1, out_dir=str(tmp_path)
        )
        benchmark.main(args)
    rows = list(csv.DictReader(open(tmp_path / "pump_start_up.csv")))
    assert [(row["algo"], row["seed"], row["variant"]) for row in rows] == [("qrdqn", "1", "tiny"), ("qrdqn", "2", "tiny")]
    for row in rows:
        assert row["env_steps"] == "3300" and row["kept"] == "False" and row["goals_met"] == "False"
        assert int(row["final_done"]) + int(row["final_trips"]) <= 2 and int(row["noisy_done"]) <= 2
        assert (tmp_path / f"qrdqn_tiny_{row['seed']}" / "noisy_evaluation.json").is_file()
    curves = list(csv.DictReader(open(tmp_path / "curves.csv")))
    success = [(c["seed"], c["step"]) for c in curves if c["tag"] == "eval/success_rate"]
    assert success == [(seed, step) for seed in ("1", "2") for step in ("0", "500", "1000")]
    assert {c["tag"] for c in curves} >= {"eval/greedy_return", "losses/td_error", "charts/demo_share", "start_q/4"}


def test_a_run_keeps_the_start_up_while_every_later_evaluation_finishes_nine_in_ten():
    benchmark = load_script("scripts/benchmarks/benchmark_pump_start_up.py")
    nine_in_ten = float(np.float32(0.9))  # as TensorBoard stores it, a hair below 0.9
    assert benchmark.kept(True, [1.0, nine_in_ten, 1.0], episodes=10)
    assert not benchmark.kept(True, [1.0, float(np.float32(0.8))], episodes=10)
    assert not benchmark.kept(False, [], episodes=10)  # never beat the expert: nothing to keep


@pytest.mark.parametrize(
    "change, met",
    [
        ({}, True),
        ({"final_time_mean": 70.1}, False),
        ({"final_air_max_g": 40.3}, False),
        ({"final_done": 99}, False),
        ({"noisy_done": 97}, False),
        ({"noisy_trips": 1}, False),
        ({"minutes": 15.1}, False),  # the run's budget is a goal too
        ({"env_steps": 600_003}, False),
        ({"final_time_mean": None}, False),  # no start-up done
    ],
)
def test_the_goals_of_a_run(change, met):
    benchmark = load_script("scripts/benchmarks/benchmark_pump_start_up.py")
    row = {
        "final_done": 100, "final_trips": 0, "final_air_max_g": 21.5, "final_time_mean": 58.1,
        "noisy_done": 100, "noisy_trips": 0, "minutes": 6.6, "env_steps": 600_000,
    }  # fmt: skip
    assert benchmark.meets_goals({**row, **change}) is met
