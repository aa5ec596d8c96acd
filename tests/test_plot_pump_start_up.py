"""scripts/benchmarks/plot_pump_start_up.py on a small curves.csv of the benchmark's layout: each script drawn with its own
variant, the diagnosis of several runs, and the message for a variant with no runs."""

import csv

import pytest

from conftest import load_script

plot = load_script("scripts/benchmarks/plot_pump_start_up.py")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def curves(tmp_path):
    """Two seeds of QR-DQN without margin and share, one of IQN with the fading margin and one of IQN without."""
    path = tmp_path / "curves.csv"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["algo", "seed", "variant", "tag", "step", "value"])
        for algo, seed, variant in (
            ("qrdqn", 1, "no-margin-no-share"),
            ("qrdqn", 2, "no-margin-no-share"),
            ("iqn", 1, "margin-fade-0.5"),
            ("iqn", 1, "no-margin-no-share"),
        ):
            for step in (10_000, 20_000):
                for tag, value in (("eval/greedy_return", -90.0), ("eval/success_rate", 1.0), ("start_q/4", -130.0)):
                    writer.writerow([algo, seed, variant, tag, step, value])
    return path


def test_each_script_is_drawn_with_its_own_variant_else_the_first_plain_one():
    variants = ["no-margin-no-share", "iqn=margin-fade-0.5", "c51=share"]
    assert plot.variant_of("iqn", variants) == "margin-fade-0.5"
    assert plot.variant_of("c51", variants) == "share"
    assert plot.variant_of("qrdqn", variants) == "no-margin-no-share"
    assert plot.variant_of("fqf", ["iqn=margin-fade-0.5"]) is None


def test_the_recipe_files_curves_take_iqns_fading_margin_and_qrdqns_plain_runs(curves, tmp_path):
    args = plot.Args(curves=str(curves), variant=["no-margin-no-share", "iqn=margin-fade-0.5"], out=str(tmp_path / "c.png"))
    fig = plot.plot_curves(plot.read_curves(args.curves), args, plot.pyplot())
    titles = [axis.get_title() for axis in fig.axes[:2]]
    assert titles == ["qrdqn: no-margin-no-share", "iqn: margin-fade-0.5"]
    assert [len(axis.get_lines()) for axis in fig.axes[:2]] == [3, 2]  # two seeds and the 0.9 line; one seed and it
    assert plot.main(args).read_bytes().startswith(PNG_MAGIC)


def test_the_diagnosis_draws_what_waiting_to_the_time_out_is_worth(curves, tmp_path):
    args = plot.Args(
        curves=str(curves), figure="diagnosis", variant=["margin-fade-0.5"], algos=["iqn"], out=str(tmp_path / "d.png")
    )
    fig = plot.plot_diagnosis(plot.read_curves(args.curves), args, plot.pyplot())
    start_q = fig.axes[1]
    references = {
        line.get_label(): line.get_ydata()[0] for line in start_q.get_lines() if line.get_label().startswith("doing")
    }
    assert references == {"doing nothing to the time-out, γ 0.995": -128.8, "doing nothing to the time-out, γ 0.998": -209.2}
    assert plot.main(args).read_bytes().startswith(PNG_MAGIC)


def test_a_variant_without_runs_is_named_in_the_message(curves):
    args = plot.Args(curves=str(curves), variant=["share"])
    with pytest.raises(SystemExit, match="no runs of --variant share"):
        plot.plot_curves(plot.read_curves(args.curves), args, plot.pyplot())
