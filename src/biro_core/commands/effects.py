"""`biro effects [--profile P] [--json]`: the effect catalog, so a user can write --add/--effect/--drop specs.

Every effect of `biro_core.effects.CATALOG` with its one-line meaning, its parameters (SI unit,
catalog default, bounds, whether a fit may estimate it, the profile's value) and whether the
profile's default model contains it. Read from the catalog itself, so the listing cannot drift.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from biro_core.effects import CATALOG
from biro_core.profile import Profile, load_profile


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--profile", default="biro", help="vehicle profile: a bundled name or a YAML file (default biro)"
    )
    parser.add_argument("--json", action="store_true", help="print the catalog as JSON (for machines)")


def catalog(profile: Profile) -> dict[str, Any]:
    """The catalog as plain data: what `--json` prints."""
    effects = []
    for name, cls in CATALOG.items():
        values = profile.effect_values(name)
        effects.append({
            "name": name,
            "summary": cls.summary,
            "in_default_model": name in profile.model,
            "needs": list(cls.needs),
            "params": [
                {"name": p.name, "unit": p.unit, "default": p.default, "lower": p.lower, "upper": p.upper,
                 "fit": p.fit, "profile_value": values[p.name], "meaning": p.doc}
                for p in cls.params
            ],
        })
    return {"profile": profile.name, "default_model": list(profile.model), "effects": effects}


def format_catalog(data: dict[str, Any]) -> str:
    lines = [
        f"profile {data['profile']}: default model {' '.join(data['default_model'])}",
        "legend: * = in the default model; value = the profile's (the catalog default in brackets where it differs);",
        "'fit' = a diagnosis or `biro fit` may estimate it. Use as --add/--effect NAME[:param=value,...].",
    ]
    for e in data["effects"]:
        lines += ["", f"{'*' if e['in_default_model'] else ' '} {e['name']}: {e['summary']}"]
        if e["needs"]:
            lines.append(f"    needs from a ride: {', '.join(e['needs'])}")
        for p in e["params"]:
            value = f"{p['profile_value']:g}" + (f" [{p['default']:g}]" if p["profile_value"] != p["default"] else "")
            bounds = f"[{p['lower']:g}, {p['upper']:g}]"
            fit = "fit" if p["fit"] else "   "
            lines.append(f"    {p['name']:<22} {value:>14} {p['unit']:<10} {bounds:<14}{fit}  {p['meaning']}")
        if not e["params"]:
            lines.append("    (no parameters)")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    data = catalog(load_profile(args.profile))
    print(json.dumps(data, indent=2, ensure_ascii=False) if args.json else format_catalog(data))
    return 0
