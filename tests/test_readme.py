"""The README's quick commands print what the README says (scripts/check_readme.py; --all runs the long ones too)."""

import pytest

from check_readme import CHECKS, readme_text, run


@pytest.mark.parametrize("check", [check for check in CHECKS if check.quick], ids=lambda check: check.name)
def test_the_readme_says_what_its_command_prints(check):
    problems = run(check, readme_text())
    assert not problems, "\n".join(problems)


def test_a_claim_the_command_no_longer_prints_fails_the_check():
    """The check is no formality: a value the README states but the command does not print is reported."""
    (expert,) = [check for check in CHECKS if check.name == "the manual expert's baseline"]
    wrong = type(expert)(expert.name, expert.command, {"-107.03": ("baseline: return {},", "return {} but")})
    problems = run(wrong, readme_text())
    assert len(problems) == 1 and problems[0].startswith("it printed no 'return -107.03 but'")
