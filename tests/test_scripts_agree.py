"""The algos/ scripts repeat each other on purpose (one self-contained file per algorithm); the pieces that do not
depend on the algorithm must stay the same words in all of them, copies included, so that `diff` between two scripts
shows only what makes each algorithm itself, and a fix in one reaches the others."""

import ast
from pathlib import Path

import pytest

ALGOS_DIR = Path(__file__).resolve().parents[1] / "algos"
#: every script in algos/, a user's copy (c51_dueling.py) as much as the five
SCRIPTS = sorted(path.stem for path in ALGOS_DIR.glob("*.py"))
MACHINERY = "# --- the run machinery"
#: the same within a family
FAMILIES = {("c51", "os_c51"): ["project"], ("iqn", "fqf"): ["distort", "midpoints", "parse_risk"]}
#: the buffer and the demonstrations, above the machinery
SHARED = ["Batch", "ReplayBuffer", "add_demonstrations", "margin_loss"]
#: the machinery's definitions that build each script's own network
OWN = {"load_model"}
#: stretches of main() that do not depend on the algorithm: (first line, the line that ends them)
MAIN_STRETCHES = [
    pytest.param("def main(args: Args) -> None:", "    envs = make_vector_env(", id="setup"),
    pytest.param("    obs_dim, n_actions =", "\n\n", id="run_dir"),
    pytest.param("    rb = ReplayBuffer(", "    stop, steps_done = StopSignal(), start_step", id="buffer"),
    pytest.param("    stop, steps_done = StopSignal(), start_step", "        # ALGO LOGIC: ε-greedy", id="loop"),
    pytest.param("        # the instances step (in worker processes", "        # ALGO LOGIC: training", id="step"),
    pytest.param("                optimizer.zero_grad()", "            if n_updates and n_multiples(", id="update"),
    pytest.param(
        "            if n_multiples(global_step, args.num_envs, args.target_network_frequency):", "\n\n# --- the run", id="end"
    ),  # fmt: skip
]


def source(script: str) -> str:
    return (ALGOS_DIR / f"{script}.py").read_text()


def definitions(text: str) -> dict[str, str]:
    return {
        node.name: ast.get_source_segment(text, node)
        for node in ast.parse(text).body
        if isinstance(node, (ast.FunctionDef, ast.ClassDef))
    }


def stretch(script: str, first: str, end: str) -> str:
    text = source(script)
    start = text.index(first)
    return text[start : text.index(end, start)]


def differing(texts: dict[str, str]) -> list[str]:
    """The scripts whose text is not the one most of them have."""
    values = list(texts.values())
    common = max(set(values), key=values.count)
    return [script for script, text in texts.items() if text != common]


def test_every_script_has_the_run_machinery_word_for_word():
    """Below the machinery's line, every definition but the network's loader is the same text in every script."""
    machinery = {}
    for script in SCRIPTS:
        text = source(script)
        assert MACHINERY in text, f"{script}.py lacks the line {MACHINERY!r}"
        own = definitions(text[text.index(MACHINERY) :])
        machinery[script] = {name: body for name, body in own.items() if name not in OWN}
    names = {script: sorted(parts) for script, parts in machinery.items()}
    assert not differing({script: str(parts) for script, parts in names.items()}), names
    for name in names[SCRIPTS[0]]:
        assert not differing({script: parts[name] for script, parts in machinery.items()}), name


@pytest.mark.parametrize("name", SHARED)
def test_the_buffer_and_the_demonstrations_are_the_same_words_in_every_script(name):
    assert not differing({script: definitions(source(script))[name] for script in SCRIPTS})


@pytest.mark.parametrize("family, name", [(family, name) for family, names in FAMILIES.items() for name in names])
def test_each_family_shares_its_own_pieces(family, name):
    assert len({definitions(source(script))[name] for script in family}) == 1


@pytest.mark.parametrize("first, end", MAIN_STRETCHES)
def test_the_training_loop_sets_up_logs_checkpoints_and_ends_in_the_same_words(first, end):
    assert not differing({script: stretch(script, first, end) for script in SCRIPTS})


def test_a_copy_of_a_script_is_checked_too(tmp_path, monkeypatch):
    """A user's copy of c51.py in algos/ is one of the scripts these tests compare, and one whose machinery drifted
    from the others' is named."""
    texts = {script: source(script) for script in ("c51", "os_c51", "qrdqn")}
    texts["c51_dueling"] = texts["c51"].replace("one iteration of `length` envs", "one iteration")
    for script, text in texts.items():
        (tmp_path / f"{script}.py").write_text(text)
    monkeypatch.setattr("test_scripts_agree.ALGOS_DIR", tmp_path)
    stretches = {script: stretch(script, "def n_multiples", "\n\n\n") for script in texts}
    assert differing(stretches) == ["c51_dueling"]
