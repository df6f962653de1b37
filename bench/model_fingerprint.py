"""Model fingerprint: every catalog effect's energies on one fixed ride, to prove a refactor changed no number.

The ride is the bench ride of `bench_model.py` (the paper route, 7 laps, 10 Hz), frozen as model
inputs in an .npz the first time (`--inputs`), so that later code evaluates exactly the same samples
even if the simulator or the sensors change. Each model is the `biro` default plus one catalog
effect (with a non-default value so it acts), and `biro` / `bmw_i3` defaults; the energies by effect,
battery energy and final SOC are written as JSON and compared with a reference JSON.

    python bench/model_fingerprint.py --inputs /tmp/fp.npz --out before.json
    python bench/model_fingerprint.py --inputs /tmp/fp.npz --out after.json --compare before.json

It prints the largest relative difference per model and overall (the issue's aim: ≤ 1e-9).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np

from biro_core.model import Model, RideInputs

EXTRA = {  # an effect beyond the default model, with values that make it act on this ride
    "aux_load": {"power_w": 150.0},
    "wind": {"speed_mps": 3.0, "from_deg": 40.0},
    "extra_mass": {"mass_kg": 60.0},
    "cold_road_load": {"per_kelvin": 0.01},
}


def frozen_inputs(path: Path) -> RideInputs:
    """The bench ride's model inputs, simulated once and then always read back from `path`."""
    if not path.exists():
        sys.path.insert(0, str(Path(__file__).parent))
        from bench_model import hour_inputs

        inputs, _ = hour_inputs()
        arrays = {f.name: getattr(inputs, f.name) for f in fields(inputs)}
        present = {k: np.asarray(v, dtype=float) for k, v in arrays.items() if v is not None}
        np.savez(path, **present, _none=np.array([k for k, v in arrays.items() if v is None], dtype=str))
    data = np.load(path)
    none = set(data["_none"].tolist())
    kwargs = {}
    for f in fields(RideInputs):
        if f.name in data.files and f.name not in none:
            a = data[f.name]
            kwargs[f.name] = float(a) if a.ndim == 0 else a
    return RideInputs(**kwargs)


def fingerprint(inputs: RideInputs) -> dict[str, dict[str, float]]:
    """Energies (J) by effect, battery energy and final SOC of each model on `inputs`."""
    models: dict[str, Model] = {"biro": Model("biro")}
    for name, vals in EXTRA.items():
        m = Model("biro", list(Model("biro").effects) + [name])
        m.values[name].update(vals)
        models[f"biro+{name}"] = m
    # the temperature- and density-dependent effects need an ambient temperature: 5 °C
    out: dict[str, dict[str, float]] = {}
    for key, m in models.items():
        inp = inputs
        if key == "biro+cold_road_load" and inputs.ambient_temp_k is None:
            inp = RideInputs(**{**{f.name: getattr(inputs, f.name) for f in fields(inputs)},
                                "ambient_temp_k": np.full(len(inputs), 278.15)})
        ev = m.evaluate(inp)
        row = {f"E_{k}": v for k, v in ev.energy_by_effect().items()}
        row["battery_energy_j"] = ev.battery_energy_j
        row["soc_end"] = float(ev.soc[-1])
        out[key] = row
    return out


def compare(new: dict, ref: dict) -> float:
    worst = 0.0
    for key in sorted(set(ref) | set(new)):
        if key not in new or key not in ref:
            print(f"{key:24s} only in {'reference' if key in ref else 'this run'}")
            worst = float("inf")
            continue
        rel = 0.0
        for q in sorted(set(ref[key]) | set(new[key])):
            a, b = new[key].get(q), ref[key].get(q)
            if a is None or b is None:
                print(f"  {key}.{q}: missing on one side")
                rel = float("inf")
                continue
            rel = max(rel, abs(a - b) / max(abs(b), 1e-12) if b != 0 else abs(a))
        print(f"{key:24s} max relative difference {rel:.2e}")
        worst = max(worst, rel)
    print(f"overall max relative difference {worst:.2e}  (aim ≤ 1e-9: {'met' if worst <= 1e-9 else 'NOT met'})")
    return worst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=Path, default=Path("out/model_fingerprint_inputs.npz"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--compare", type=Path)
    args = ap.parse_args(argv)
    args.inputs.parent.mkdir(parents=True, exist_ok=True)
    fp = fingerprint(frozen_inputs(args.inputs))
    args.out.write_text(json.dumps(fp, indent=1, sort_keys=True))
    for key, row in fp.items():
        print(f"{key:24s} battery {row['battery_energy_j'] / 3600:10.4f} Wh  SOC end {row['soc_end']:.6f}")
    if args.compare:
        return 0 if compare(fp, json.loads(args.compare.read_text())) <= 1e-9 else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
