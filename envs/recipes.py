"""Training recipes: the tuned flags of a task in one TOML file that every algorithm script reads.

A recipe (``recipes/pump_start_up.toml``) holds the flags all five scripts share at the top,
by their ``Args`` names (``learning_rate = 5e-4``, ``env_kwargs = {observe_flow_error = true}``),
and each script's own sizes in a table of its own (``[qrdqn]``, ``[iqn]``, ...)::

    python algos/qrdqn.py --recipe recipes/pump_start_up.toml --seed 2

The table a script reads is the one its ``RECIPE_TABLE`` names at its top, not its file name, so
that a copy (``algos/c51_dueling.py`` with ``RECIPE_TABLE = "c51"``) trains from its original's
table; a script whose table the recipe lacks gets the shared flags alone, and a note that says so.
The other tables (those of `SCRIPTS` and any other ``[name]`` table of the file) are never shared
flags. Flags given on the command line override the recipe's. RL Baselines3 Zoo keeps its tuned
settings per environment in files of the same kind.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

#: the shipped scripts' tables (their RECIPE_TABLEs), which a recipe may hold
SCRIPTS = ("c51", "os_c51", "qrdqn", "iqn", "fqf")
#: a ``[name]`` table header on a line of its own (inline tables, ``env_kwargs = {...}``, are flags)
TABLE_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_-]+)\s*\]", re.MULTILINE)
#: the project's root: a relative recipe path not found from the working directory is looked up here
PROJECT = Path(__file__).resolve().parents[1]


def recipe_path(path: str | Path) -> Path:
    """The recipe file: a relative path is looked up from the working directory, then from the project's root,
    so that ``recipes/pump_start_up.toml`` names the shipped recipe from anywhere (a benchmark's runs work in
    folders of their own)."""
    path = Path(path)
    if not path.is_file() and not path.is_absolute() and (PROJECT / path).is_file():
        path = PROJECT / path
    if not path.is_file():
        raise SystemExit(f"error: --recipe {path}: no such file (the project's recipes are in recipes/).")
    return path


def read_recipe(path: str | Path) -> dict[str, Any]:
    """The whole recipe file as a dict (the shared flags and one table per script), found as `recipe_path` says."""
    path = recipe_path(path)
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise SystemExit(f"error: --recipe {path} is not valid TOML: {error}")


def recipe_tables(path: str | Path) -> set[str]:
    """The names of the recipe's ``[name]`` tables, those of other scripts than the shipped five included."""
    return set(TABLE_HEADER.findall(recipe_path(path).read_text()))


def recipe_flags(path: str | Path, table: str) -> dict[str, Any]:
    """The flags a script reading `table` (its RECIPE_TABLE) gets from the recipe: the shared ones, with its own
    table's over them. No other table is a shared flag: neither those of `SCRIPTS` nor any other ``[name]``."""
    recipe = read_recipe(path)
    tables = set(SCRIPTS) | recipe_tables(path) | {table}
    shared = {key: value for key, value in recipe.items() if key not in tables}
    return {**shared, **recipe.get(table, {})}


def recipe_words(path: str | Path, table: str, args_class: type) -> list[str]:
    """The recipe's flags for a script that reads `table` (its RECIPE_TABLE), as command-line words, ``["--gamma",
    "0.995", "--env-kwargs", ...]``: put before the command line's own, which then override them (the last of a
    repeated flag wins). Where the recipe has no such table, a one-line note says that only its shared flags apply.
    A name that is no field of `args_class` stops with a message that names it; the script's parser checks the
    values."""
    names = [field.name for field in dataclasses.fields(args_class)]
    if table not in read_recipe(path):
        print(f"note: --recipe {path} has no [{table}] table, so only its shared flags apply (RECIPE_TABLE = {table!r}).")
    words, unknown = [], []
    for name, value in recipe_flags(path, table).items():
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
        raise SystemExit(
            f"error: --recipe {path}: {', '.join(unknown)} name no flag of {script_name(args_class, table)} (see its --help)."
        )
    return words


def script_name(args_class: type, table: str) -> str:
    """The script's file name, by the default of its ``exp_name`` (the file's own name), else its table's."""
    default = {field.name: field.default for field in dataclasses.fields(args_class)}.get("exp_name")
    return f"{default if isinstance(default, str) else table}.py"
