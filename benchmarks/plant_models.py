"""Hand-written against symbolic plant models: the time of ``linearize(x, u)``.

For each thesis plant (car, CSTR, ship, two-link arm, Van de Vusse) one call of
``linearize`` (f, ∂f/∂x, ∂f/∂u) on the nodes of the scenario's OCP, leading shape (N,)
with N its ``Config.intervals``, once with the hand-written model and once with the same
equations as a `SymbolicPlantModel` (`drake_mpfc.thesis.*_symbolic_model`, compiled by
`NumpyFunction`). The two are called alternately (the order swapped every repetition) on
the same random points in the plant's operating range; reported are the medians over the
repetitions and their ratio symbolic / hand-written, measured in the same run (target:
within 2x), with the largest relative difference of the results and the symbolic model's
construction time. Writes the section ``plant_models`` of benchmarks/RESULTS.md.

    python benchmarks/plant_models.py [--repeats 3000] [--no-write]
"""

from __future__ import annotations

import argparse
import datetime
import time

import numpy as np
from common import machine, machine_line, write_section

from drake_mpfc.plants import CarModel, CstrModel, ShipModel, TwoLinkArmModel, VanDeVusseModel
from drake_mpfc.scenarios import car_mpfc, cstr_tracking, robot_mpfc, ship_mpfc, vdv_feedforward
from drake_mpfc.thesis.car import car_symbolic_model
from drake_mpfc.thesis.cstr import cstr_symbolic_model
from drake_mpfc.thesis.robot import PLANT_PARAMS, two_link_arm_symbolic_model
from drake_mpfc.thesis.ship import ship_symbolic_model
from drake_mpfc.thesis.van_de_vusse import van_de_vusse_symbolic_model

# name, hand-written model, symbolic model of it, scenario Config (N), (x, u) ranges
PLANTS = (
    ("car (5.13)", CarModel, car_symbolic_model, car_mpfc.Config,
     ([-30, -5, -3], [0, 5, 3]), ([0, -0.63], [6, 0.63])),
    ("CSTR (3.53)", CstrModel, cstr_symbolic_model, cstr_tracking.Config,
     ([0.1, 300], [0.9, 400]), ([270], [350])),
    ("ship (4.6)", ShipModel, ship_symbolic_model, ship_mpfc.Config,
     ([-1e3, -1e3, -3, -0.05], [1e3, 1e3, 3, 0.05]), ([-0.85], [0.85])),
    ("two-link arm (5.21)", lambda: TwoLinkArmModel(PLANT_PARAMS), two_link_arm_symbolic_model,
     robot_mpfc.Config, ([-7, -7, -4.7, -4.7], [7, 7, 4.7, 4.7]), ([-4e3, -4e3], [4e3, 4e3])),
    ("Van de Vusse (4.62)", VanDeVusseModel, van_de_vusse_symbolic_model,
     vdv_feedforward.Config, ([2, 0.5, 100], [4, 1.5, 115]), ([0, 106.2], [40, 115])),
)


def _points(rng, n, bounds):
    lower, upper = (np.asarray(b, dtype=float) for b in bounds)
    return lower + (upper - lower) * rng.uniform(size=(n, lower.size))


def measure(name, make_hand, make_symbolic, config, x_range, u_range, repeats, rng) -> dict:
    hand = make_hand()
    t0 = time.perf_counter()
    sym = make_symbolic(hand)
    build = time.perf_counter() - t0
    N = config().intervals
    x, u = _points(rng, N, x_range), _points(rng, N, u_range)
    difference = max(float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
                     for a, b in zip(sym.linearize(x, u), hand.linearize(x, u)))
    times = {"hand": [], "symbolic": []}
    models = (("hand", hand), ("symbolic", sym))
    for k in range(repeats):
        for key, model in (models if k % 2 == 0 else models[::-1]):
            t = time.perf_counter()
            model.linearize(x, u)
            times[key].append(time.perf_counter() - t)
    hand_us, sym_us = (1e6 * float(np.median(times[k])) for k in ("hand", "symbolic"))
    return dict(name=name, N=N, nx=hand.nx, nu=hand.nu, hand=hand_us, symbolic=sym_us,
                ratio=sym_us / hand_us, difference=difference, build=build,
                operations=len(sym._fAB._program))


def markdown(info, args, rows) -> str:
    lines = [
        "## Plant models: hand-written against symbolic (benchmarks/plant_models.py)", "",
        f"Run {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
        f"`python benchmarks/plant_models.py --repeats {args.repeats}`.",
        machine_line(info) + ".", "",
        "One call of `linearize(x, u)` (f, ∂f/∂x, ∂f/∂u) on N nodes (N = the scenario's "
        "`Config.intervals`), the hand-written model and the same equations as a "
        "`SymbolicPlantModel` called alternately on the same random points; medians over "
        f"{args.repeats} repetitions each. Largest difference: the largest |symbolic - "
        "hand-written| entry of f, ∂f/∂x or ∂f/∂u over that array's largest |entry|; "
        "operations: the generated program's numpy calls.", "",
        "| plant | nx, nu | N | hand-written [µs] | symbolic [µs] | symbolic / hand-written "
        "| largest difference | operations | symbolic model built in [ms] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['name']} | {r['nx']}, {r['nu']} | {r['N']} | {r['hand']:.1f} "
                     f"| {r['symbolic']:.1f} | {r['ratio']:.2f} | {r['difference']:.1e} "
                     f"| {r['operations']} | {1e3 * r['build']:.0f} |")
    lines += ["", "Target: symbolic / hand-written within 2."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3000, help="calls of each model per plant")
    ap.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        raise SystemExit("--repeats must be >= 1")
    info = machine()
    rng = np.random.default_rng(0)
    rows = [measure(*plant, args.repeats, rng) for plant in PLANTS]
    text = markdown(info, args, rows)
    print(text)
    if not args.no_write:
        write_section("plant_models", text)


if __name__ == "__main__":
    main()
