"""Training recipes: the tuned flags of a task in one TOML file that every algorithm script reads.

A recipe (``recipes/pump_start_up.toml``) holds the flags all five scripts share at the top,
by their ``Args`` names (``learning_rate = 5e-4``, ``env_kwargs = {observe_flow_error = true}``),
and each script's own sizes in a table named after it (``[qrdqn]``, ``[iqn]``, ...)::

    python algos/qrdqn.py --recipe recipes/pump_start_up.toml --seed 2

Flags given on the command line override the recipe's. RL Baselines3 Zoo keeps its tuned
settings per environment in files of the same kind.
"""

from __future__ import annotations

import dataclasses
import difflib
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

#: the scripts whose own tables a recipe may hold
SCRIPTS = ("c51", "os_c51", "qrdqn", "iqn", "fqf")
#: the project's root: a relative recipe path not found from the working directory is looked up here
PROJECT = Path(__file__).resolve().parents[1]


def read_recipe(path: str | Path) -> dict[str, Any]:
    """The whole recipe file as a dict (the shared flags and one table per script). A relative path is
    looked up from the working directory, then from the project's root, so that ``recipes/pump_start_up.toml``
    names the shipped recipe from anywhere (a benchmark's runs work in folders of their own)."""
    path = Path(path)
    if not path.is_file() and not path.is_absolute() and (PROJECT / path).is_file():
        path = PROJECT / path
    if not path.is_file():
        raise SystemExit(f"error: --recipe {path}: no such file (the project's recipes are in recipes/).")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise SystemExit(f"error: --recipe {path} is not valid TOML: {error}")


def recipe_flags(path: str | Path, script: str) -> dict[str, Any]:
    """The flags of `script` in the recipe: the shared ones with the script's own table over them."""
    recipe = read_recipe(path)
    shared = {key: value for key, value in recipe.items() if key not in SCRIPTS}
    return {**shared, **recipe.get(script, {})}


def recipe_words(path: str | Path, script: str, args_class: type) -> list[str]:
    """The recipe's flags for `script` as command-line words, ``["--gamma", "0.995", "--env-kwargs", ...]``: put
    before the command line's own, which then override them (the last of a repeated flag wins). A name that is no
    field of `args_class` stops with a message that names it; the script's parser checks the values."""
    names = [field.name for field in dataclasses.fields(args_class)]
    words, unknown = [], []
    for name, value in recipe_flags(path, script).items():
        if name not in names:
            close = difflib.get_close_matches(name, names, n=1)
            unknown.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            continue
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool):
            words.append(flag if value else "--no-" + name.replace("_", "-"))
        elif isinstance(value, dict):
            words += [flag, *(str(word) for item in value.items() for word in item)]
        elif isinstance(value, list):
            words += [flag, *map(str, value)]
        else:
            words += [flag, str(value)]
    if unknown:
        raise SystemExit(f"error: --recipe {path}: {', '.join(unknown)} name no flag of {script}.py (see its --help).")
    return words
