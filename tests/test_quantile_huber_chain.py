"""scripts/benchmarks/quantile_huber_chain.py: on a noisy chain whose return is known exactly, QR-DQN's
quantile Huber loss with kappa 1 learns the start state's distribution narrower than with kappa 0.1,
which comes within a few per cent of the true width."""

import re

import pytest

from conftest import load_script

chain = load_script("scripts/benchmarks/quantile_huber_chain.py")


def test_kappa_one_narrows_the_learnt_distribution_along_the_chain(capsys):
    wide, narrow = chain.main(chain.Args(kappas=[0.1, 1.0], length=30, iterations=600))
    assert "true start distribution: -20.40 ± 2.39" in capsys.readouterr().out
    for row in (wide, narrow):  # the mean is learnt either way: what kappa changes is the spread
        assert row["mean"] == pytest.approx(-20.40, abs=0.2)
    assert wide["width_ratio"] == pytest.approx(1.0, abs=0.06)
    assert narrow["width_ratio"] < wide["width_ratio"] - 0.1
    assert narrow["w1_over_width"] > 2 * wide["w1_over_width"]


@pytest.mark.parametrize(
    "flags, message",
    [
        (dict(kappas=[]), "--kappas"),
        (dict(kappas=[1.0, 0.0]), "--kappas"),
        (dict(n_step=0), "--n-step (0) must be at least 1"),
        (dict(gamma=1.5), "--gamma (1.5) must be in (0, 1]"),
        (dict(sigma=0.0), "--sigma (0.0)"),
    ],
)
def test_bad_settings_are_refused_with_the_flag_named(flags, message):
    with pytest.raises(SystemExit, match=re.escape(message)):
        chain.main(chain.Args(**flags))
