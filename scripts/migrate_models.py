"""Convert model files saved before the flags were cut (issue 47) to what today's algos/ scripts load.

Their weights stay as they are; their saved flags take today's names: the two n-step cut switches become
--n-step-cut, --risk-measure and --risk-eta become --risk ("cvar:0.25"), and an FQF agent's two state dicts
(ψ's and ξ's) become the one of its agent. Flags no script has any more are dropped (FQF's --ent-coef, cut
later, from files of today's form too), and where one had a value other than its old default, the file keeps it
under "removed_flags", so that it still says how it was trained. Files already converted are left alone; each file
is rewritten in place:

    python scripts/migrate_models.py runs/<run>/iqn.pt runs/<run>/best.pt
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import torch
import tyro

from analysis_common import ALGOS_DIR, import_script

#: the flags issue 47 removed or renamed, with the default each had
OLD_DEFAULTS = {
    "anneal_lr": False, "gradient_steps": 1, "max_grad_norm": 0.0, "tau": 1.0, "act_with_averaged": False,
    "demo_return_bound": 0.0, "demo_td_loss": True, "demo_margin_weight": 1.0, "torch_threads": 1,
    "torch_deterministic": True, "checkpoint_interval": 10_000, "checkpoint_buffer": True, "progress_interval": 10.0,
    "distribution_log_interval": 10_000, "kappa": 1.0, "kappa_end_fraction": 0.1, "kappa_end": None, "num_cosines": 64,
    "n_step_stop_at_exploration": False, "n_step_stop_off_greedy": False, "risk_measure": "neutral", "risk_eta": None,
    "ent_coef": 0.0,
}  # fmt: skip
#: the η each risk measure took when --risk-eta was not given
RISK_ETA = {"cvar": 0.25, "wang": -0.75, "cpw": 0.71, "pow": -2.0}


def script_fields(saved: dict) -> dict:
    """The flags of the script that saved the file (its exp_name's), today."""
    name = saved["args"]["exp_name"]
    return import_script(ALGOS_DIR / f"{name}.py", name=name).Args.__dataclass_fields__


def is_old(saved: dict) -> bool:
    """Whether the file was saved before issue 47 (its flags have no --n-step-cut) or holds a flag its script has
    no more (FQF's --ent-coef went later)."""
    if not (isinstance(saved, dict) and "args" in saved):
        return False
    return "n_step_cut" not in saved["args"] or any(key not in script_fields(saved) for key in saved["args"])


def migrate(saved: dict) -> dict:
    """The model file's contents as today's scripts save them."""
    old, fields = saved["args"], script_fields(saved)
    args = {key: value for key, value in old.items() if key in fields}
    cuts = old.get("n_step_cut") or (
        "off-greedy"
        if old.get("n_step_stop_off_greedy")
        else "exploration"
        if old.get("n_step_stop_at_exploration")
        else "none"
    )
    args["n_step_cut"] = cuts
    if "risk" in fields and "risk" not in old:
        measure, eta = old.get("risk_measure", "neutral"), old.get("risk_eta")
        args["risk"] = measure if measure == "neutral" else f"{measure}:{RISK_ETA[measure] if eta is None else eta}"
    renamed = {"n_step_stop_off_greedy", "n_step_stop_at_exploration", "risk_measure", "risk_eta"}
    removed = {}
    for key, value in old.items():
        default = old.get("num_tau_samples") if key == "num_tau_prime_samples" else OLD_DEFAULTS.get(key)
        if key not in fields and key not in renamed and value != default:
            removed[key] = value
    new = {key: value for key, value in saved.items() if key not in ("args", "fraction_state_dict")}
    if "fraction_state_dict" in saved:  # FQF: ψ's and ξ's state dicts, now its agent's
        new["model_state_dict"] = {f"quantile_network.{key}": value for key, value in saved["model_state_dict"].items()}
        new["model_state_dict"].update(
            {f"fraction_network.{key}": value for key, value in saved["fraction_state_dict"].items()}
        )
    return {**new, "args": args, **({"removed_flags": removed} if removed else {})}


@dataclass
class Args:
    models: tyro.conf.Positional[list[str]] = field(default_factory=list)
    """the model files (--save-model's, best.pt) to convert in place"""


def main(args: Args) -> int:
    if not args.models:
        raise SystemExit("error: name the model files to convert, e.g. runs/<run>/iqn.pt")
    for path in map(Path, args.models):
        if not path.is_file():
            raise SystemExit(f"error: {path}: no such file")
        saved = torch.load(path, map_location="cpu", weights_only=False)
        if not is_old(saved):
            print(f"{path}: already in today's form" if isinstance(saved, dict) and "args" in saved else f"{path}: no model")
            continue
        new = migrate(saved)
        torch.save(new, path)
        removed = ", ".join(f"{key}={value}" for key, value in new.get("removed_flags", {}).items())
        print(f"{path}: converted" + (f" (trained with flags no script has now: {removed})" if removed else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main(tyro.cli(Args)))
