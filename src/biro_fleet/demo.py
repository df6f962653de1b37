"""A synthetic fleet for tests and the demo (`biro fleet --demo N`): N cars × M rides of the virtual car.

Every car differs a little from the profile (C_r ±3 %, R_i ±4 %, drive losses ±3 %: the spread of
real cars of one type), every ride has its own crew (1-2 people, logged in `crew_mass_kg`),
temperature (−5..30 °C), route or cycle (the paper route with its hills, one or two ECE-15 loops,
the WMTC part 1 opening; driven at 85-100 % of the cycle's speeds), start SOC and sensor noise
(`biro_core.sensors`). Rides are short (≈3-8 min at 2 Hz) so a 30 × 20 fleet is made in well under
a minute. One ride a day per car, at a random hour.

Some cars get a planted fault from a given ride (day) on, one of the four an operator must find:
`heater` (aux_load, a heater stuck on), `rolling` (+20 % rolling resistance: a dragging brake, low
tyres), `battery` (+30 % R_i: an aged pack), `load` (60 kg left in the car). `truth.json` beside the
rides says which car, which fault, from which ride and date.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from biro_core.cycles import Cycle, ece15, load_cycle
from biro_core.model import Model
from biro_core.profile import load_profile
from biro_core.sensors import apply_sensor_noise
from biro_core.simulate import simulate, telemetry_columns
from biro_core.telemetry import telemetry_from_columns, write_telemetry

FAULTS = {
    # kind: (what the operator is told, effect changed in the virtual car)
    "heater": "heater stuck on (aux_load)",
    "rolling": "+20 % rolling resistance (rolling.c_r)",
    "battery": "+30 % internal resistance (battery_resistance.r_i_ohm)",
    "load": "60 kg load left in the car (extra_mass)",
}
FAULT_ORDER = ("heater", "rolling", "battery", "load")
HEATER_W = 400.0
ROLLING_FACTOR = 1.20
BATTERY_FACTOR = 1.30
LOAD_KG = 60.0
DT_S = 0.5  # 2 Hz: enough for the acceleration the diagnosis derives, and fast
FIRST_DAY = datetime(2026, 1, 5, tzinfo=UTC)
TRUTH_FILE = "truth.json"


@dataclass
class CarPlan:
    """One car of the synthetic fleet: its own spread around the profile, and its planted fault if any."""

    vehicle_id: str
    rides: int
    seed: int
    c_r_factor: float = 1.0
    r_i_factor: float = 1.0
    loss_factor: float = 1.0
    fault: str | None = None
    fault_from_ride: int | None = None  # index (0-based, in time order) of the first faulty ride
    ride_ids: list[str] = field(default_factory=list)
    start_utc: list[str] = field(default_factory=list)


def plan_fleet(cars: int, rides: int, faults: int | None = None, seed: int = 0) -> list[CarPlan]:
    """The fleet's cars; `faults` (default: 1 in 5, at least one of each kind when there is room) are
    spread over the cars, each starting between 30 % and 65 % of the car's rides."""
    rng = np.random.default_rng(seed)
    n_faults = max(min(cars, len(FAULT_ORDER)), cars // 5) if faults is None else min(faults, cars)
    faulty = sorted(rng.choice(cars, size=n_faults, replace=False).tolist())
    plans = []
    for k in range(cars):
        p = CarPlan(
            vehicle_id=f"car-{k + 1:03d}", rides=rides, seed=int(rng.integers(1 << 31)),
            c_r_factor=float(1 + 0.03 * rng.standard_normal()), r_i_factor=float(1 + 0.04 * rng.standard_normal()),
            loss_factor=float(1 + 0.03 * rng.standard_normal()),
        )
        if k in faulty:
            p.fault = FAULT_ORDER[faulty.index(k) % len(FAULT_ORDER)]
            p.fault_from_ride = int(rng.integers(max(3, int(0.3 * rides)), max(4, int(0.65 * rides) + 1)))
        day0 = FIRST_DAY + timedelta(days=int(rng.integers(0, 3)))
        for j in range(rides):
            start = day0 + timedelta(days=j, hours=float(rng.uniform(7, 19)))
            p.ride_ids.append(f"{p.vehicle_id}-r{j + 1:03d}")
            p.start_utc.append(start.replace(microsecond=0).isoformat())
        plans.append(p)
    return plans


def _cycle(kind: int, speed_factor: float) -> Cycle:
    if kind == 0:
        c = load_cycle("paper-route")
    elif kind in (1, 2):
        base = ece15(DT_S)
        loops = kind
        t = np.concatenate([base.t_s + i * (base.t_s[-1] + DT_S) for i in range(loops)])
        v = np.tile(base.speed_mps, loops)
        c = Cycle(f"ece15x{loops}", t, v)
    else:
        w = load_cycle("wmtc1")
        keep = w.t_s <= 360.0
        c = Cycle("wmtc1-360s", w.t_s[keep], w.speed_mps[keep])
    return Cycle(c.name, c.t_s, c.speed_mps * speed_factor, c.route, list(c.notes))


def _car_model(plan: CarPlan, profile: str, faulty: bool) -> Model:
    model = Model(load_profile(profile))
    model.values["rolling"]["c_r"] *= plan.c_r_factor * (ROLLING_FACTOR if faulty and plan.fault == "rolling" else 1)
    model.values["battery_resistance"]["r_i_ohm"] *= plan.r_i_factor * (
        BATTERY_FACTOR if faulty and plan.fault == "battery" else 1)
    for p in ("c1_w_s_per_rad", "c2_w_per_nm2"):
        model.values["motor_losses"][p] *= plan.loss_factor
    if faulty and plan.fault == "heater":
        model = model.with_effect("aux_load", {"power_w": HEATER_W})
    if faulty and plan.fault == "load":
        model = model.with_effect("extra_mass", {"mass_kg": LOAD_KG})
    return model


def write_car(plan: CarPlan, root: str | Path, profile: str = "biro") -> list[str]:
    """Simulate and write every ride of one car under root/<vehicle_id>/ (one task of the demo)."""
    rng = np.random.default_rng(plan.seed)
    folder = Path(root) / plan.vehicle_id
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for j in range(plan.rides):
        faulty = plan.fault is not None and j >= (plan.fault_from_ride or 0)
        model = _car_model(plan, profile, faulty)
        crew = float(rng.choice([1, 1, 1, 2]) * rng.uniform(60, 95))
        temp = float(rng.uniform(-5, 30))
        cycle = _cycle(int(rng.integers(0, 4)), float(rng.uniform(0.85, 1.0)))
        sim = simulate(model, cycle, crew_mass_kg=crew, soc0=float(rng.uniform(0.45, 0.95)), dt=DT_S,
                       ambient_temp_c=temp)
        columns = apply_sensor_noise(telemetry_columns(sim), rng, wheel_radius_m=model.wheel_radius)
        meta = {
            "vehicle": model.profile.name, "crew_mass_kg": f"{crew:.1f}", "vehicle_id": plan.vehicle_id,
            "ride_id": plan.ride_ids[j], "start_utc": plan.start_utc[j], "source": "biro fleet --demo",
            "cycle": cycle.name,
        }
        path = folder / f"{plan.ride_ids[j]}.csv"
        write_telemetry(path, telemetry_from_columns(columns, meta))
        paths.append(str(path))
    return paths


def truth(plans: list[CarPlan]) -> dict:
    """What was planted: per faulty car the fault, its first ride and date; the clean cars; each car's spread."""
    return {
        "faults": {
            p.vehicle_id: {
                "fault": p.fault, "what": FAULTS[p.fault], "from_ride_index": p.fault_from_ride,
                "from_ride_id": p.ride_ids[p.fault_from_ride], "from_utc": p.start_utc[p.fault_from_ride],
            }
            for p in plans if p.fault
        },
        "clean": [p.vehicle_id for p in plans if not p.fault],
        "cars": {p.vehicle_id: {k: v for k, v in asdict(p).items() if k not in ("ride_ids", "start_utc")}
                 for p in plans},
    }


def write_truth(plans: list[CarPlan], root: str | Path) -> Path:
    path = Path(root) / TRUTH_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(truth(plans), indent=2), encoding="utf-8")
    return path


def read_truth(root: str | Path) -> dict | None:
    """The planted faults of a synthetic fleet folder, None for a real one."""
    path = Path(root) / TRUTH_FILE
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


EXPECTED_EFFECT = {"heater": "aux_load", "rolling": "rolling", "battery": "battery_resistance", "load": "extra_mass"}
DATE_TOLERANCE_RIDES = 2


def score(truth_data: dict, flags_by_car: dict[str, list]) -> dict:
    """The planted faults against the flags (`history.Flag` lists by car): found (on its car, start within
    DATE_TOLERANCE_RIDES rides), named right, missed; flags on clean cars (false flags)."""
    found, missed, wrong_kind = [], [], []
    for car, f in truth_data["faults"].items():
        near = [g for g in flags_by_car.get(car, [])
                if abs(g.ride_index - f["from_ride_index"]) <= DATE_TOLERANCE_RIDES]
        if near:
            g = max(near, key=lambda g: abs(g.z))
            item = {"vehicle_id": car, "fault": f["fault"], "planted_from": f["from_ride_id"],
                    "flagged_from": g.from_ride_id, "rides_off": g.ride_index - f["from_ride_index"],
                    "effect": g.effect, "kind_right": g.effect == EXPECTED_EFFECT[f["fault"]]}
            found.append(item)
            if not item["kind_right"]:
                wrong_kind.append(item)
        else:
            missed.append({"vehicle_id": car, "fault": f["fault"], "planted_from": f["from_ride_id"],
                           "flags": [g.describe() for g in flags_by_car.get(car, [])]})
    false_flags = [{"vehicle_id": car, "flags": [g.describe() for g in flags_by_car[car]]}
                   for car in truth_data["clean"] if flags_by_car.get(car)]
    return {"planted": len(truth_data["faults"]), "found": found, "missed": missed, "wrong_kind": wrong_kind,
            "clean": len(truth_data["clean"]), "false_flags": false_flags}
