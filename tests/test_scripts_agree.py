"""The five algos/ scripts repeat each other on purpose (one self-contained file per algorithm); the
pieces that do not depend on the algorithm must stay the same words in all of them, so that `diff`
between two scripts shows only what makes each algorithm itself, and a fix in one reaches the others."""

import ast
from pathlib import Path

import pytest

ALGOS_DIR = Path(__file__).resolve().parents[1] / "algos"
SCRIPTS = ["c51", "os_c51", "qrdqn", "iqn", "fqf"]
#: functions and classes every script has, word for word
SHARED = [
    "check_spaces",
    "make_env",
    "set_up_torch",
    "make_vector_env",
    "Batch",
    "ReplayBuffer",
    "add_demonstrations",
    "margin_loss",
    "StopSignal",
    "make_run_dir",
    "open_writer",
    "Bookkeeping",
    "save_checkpoint",
    "load_checkpoint",
    "replay_episodes",
    "resume_run",
    "duration",
    "linear_schedule",
    "n_multiples",
    "greedy_returns",
    "evaluate",
    "evaluate_final_model",
]
#: the same within a family
FAMILIES = {("c51", "os_c51"): ["default_support", "project"], ("iqn", "fqf"): ["distort", "midpoints"]}
#: stretches of main() that do not depend on the algorithm: (first line, the line that ends them)
MAIN_STRETCHES = [
    pytest.param(
        "    if checkpoint is None:\n        obs, _ = envs.reset", "    def save_model(path: str) -> None:", id="setup"
    ),
    pytest.param("    no_fmu_errors = np.zeros", "        # ALGO LOGIC: ε-greedy", id="loop"),
    pytest.param(
        "        next_obs, rewards, terminations, truncations, infos = envs.step(actions)",
        "        # ALGO LOGIC: training",
        id="logging",
    ),
    pytest.param(
        '            writer.add_scalar("eval/greedy_return"',
        "        if n_multiples(global_step, args.num_envs, args.distribution_log_interval):",
        id="evaluation",
    ),
    pytest.param("        steps_done = global_step + args.num_envs", "\n\nif __name__", id="end"),
]


def source(script: str) -> str:
    return (ALGOS_DIR / f"{script}.py").read_text()


def definitions(script: str) -> dict[str, str]:
    text = source(script)
    return {
        node.name: ast.get_source_segment(text, node)
        for node in ast.parse(text).body
        if isinstance(node, (ast.FunctionDef, ast.ClassDef))
    }


def stretch(script: str, first: str, end: str) -> str:
    text = source(script)
    start = text.index(first)
    return text[start : text.index(end, start)]


@pytest.mark.parametrize("name", SHARED)
def test_the_shared_pieces_are_the_same_words_in_all_five(name):
    texts = {script: definitions(script)[name] for script in SCRIPTS}
    assert len(set(texts.values())) == 1, {script: text.splitlines()[:3] for script, text in texts.items()}


@pytest.mark.parametrize("family, name", [(family, name) for family, names in FAMILIES.items() for name in names])
def test_each_family_shares_its_own_pieces(family, name):
    assert len({definitions(script)[name] for script in family}) == 1


@pytest.mark.parametrize("first, end", MAIN_STRETCHES)
def test_the_training_loop_logs_checkpoints_and_ends_in_the_same_words(first, end):
    texts = {script: stretch(script, first, end) for script in SCRIPTS}
    assert len(set(texts.values())) == 1, [script for script in SCRIPTS if texts[script] != texts["qrdqn"]]
