"""GEKKO (the paper's APM) on the tracking problems of bench_mpc.py: run with a Python that has gekko.

    /tmp/gekko-venv/bin/python bench/gekko_tracking_peer.py PROBLEMS.json SOLVER   (SOLVER: apopt | ipopt)

Reads the problems bench_mpc.py wrote (one per sampled closed-loop state: v0, bias, the force before,
the reference and the model's resistance R(v) = r0[k] + r2·v² along the horizon, taken from
`MpcPhysics.resist`), solves each as GEKKO's local APM (`remote=False`) would in a loop (the
parameters updated, the model re-solved), and prints JSON: ms per solve and the first force.
It imports nothing of biro, so it runs in a venv of its own (gekko is not a project dependency).
"""

from __future__ import annotations

import json
import sys
import time


def main() -> int:
    from gekko import GEKKO

    data = json.loads(open(sys.argv[1], encoding="utf-8").read())
    solver = {"apopt": 1, "ipopt": 3}[sys.argv[2]]
    n, dt, mass = data["n"], data["dt"], data["eff_mass"]
    q, wf = data["w_speed"], data["w_force"]
    m = GEKKO(remote=False)
    m.options.SOLVER = solver
    m.options.IMODE = 3
    v0, bias, f_prev = m.Param(0.0), m.Param(0.0), m.Param(0.0)
    target = [m.Param(0.0) for _ in range(n)]
    r0 = [m.Param(0.0) for _ in range(n)]
    f = [m.Var(0.0, lb=-data["max_brake"], ub=data["max_force"]) for _ in range(n)]
    v = [m.Var(0.0, lb=-1.0, ub=data["top_speed"] + 1.0) for _ in range(n)]
    prev = v0
    for k in range(n):
        m.Equation(v[k] == prev + dt / mass * (f[k] - r0[k] - data["r2"] * prev**2 - bias))
        m.Equation(f[k] * prev <= data["max_power"])
        prev = v[k]
    m.Minimize(q * sum((v[k] - target[k]) ** 2 for k in range(n))
               + wf * ((f[0] - f_prev) ** 2 + sum((f[k] - f[k - 1]) ** 2 for k in range(1, n))))
    out = []
    for prob in data["problems"]:
        v0.value, bias.value, f_prev.value = prob["v0"], prob["bias"], prob["f_prev"]
        for k in range(n):
            target[k].value, r0[k].value = prob["target"][k], prob["r0"][k]
        start = time.perf_counter()
        try:
            m.solve(disp=False)
            ok, first = True, float(f[0].value[0])
        except Exception:  # GEKKO raises on a failed solve
            ok, first = False, float("nan")
        out.append({"ms": 1000.0 * (time.perf_counter() - start), "ok": ok, "force0": first})
    m.cleanup()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
