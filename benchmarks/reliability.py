"""Reliability of the closed loops under faults: what holds and what does not.

Each path-following scenario (car_mpfc, ship_mpfc, robot_mpfc) runs from the thesis's
initial condition, nominal and under one fault at a time (the scenarios' Config fields,
so each row is also a command line: ``python -m drake_mpfc run SCENARIO --set ...``):
measurement noise, a constant input bias, a one-period input delay, a model mismatch of
the simulated plant (the ship's rudder gain K, ``plant_params``; the arm's payload at
the tool, ``payload``), each mismatch and a bias also with offset-free MPFC
(``offset_free``, the EKF of (x, d) in the loop). Reported per run: failed solves
(fallbacks), samples applied without converging, whether θ stayed in the path's domain,
when θ reached the path's end (car, robot; the ship's path outlasts the run), the
final path error and its largest value over the closing window (ship: the last 600 s;
car, robot: the last second), and the largest violation of the input bounds and of the
state bounds (the arm's joint speeds beyond 1.5π). The table goes into
benchmarks/RESULTS.md between ``<!-- reliability:start -->`` and
``<!-- reliability:end -->`` and is printed (the README's reliability section is a copy).

    python benchmarks/reliability.py [--no-write]

About 10 minutes on the loaded 2-CPU machine of RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime
import time

import common
import numpy as np

from drake_mpfc.scenarios import car_mpfc, robot_mpfc, ship_mpfc

CAR = dict(duration=12.0)
SHIP = dict()
ROBOT = dict(mode=robot_mpfc.Mode.RTI, meshcat=False, duration=3.5)

CASES = (
    ("car_mpfc", car_mpfc, CAR, (
        ("nominal", {}),
        ("noise σ = (0.01 m, 0.01 m, 0.002 rad)",
         {"measurement_noise": (0.01, 0.01, 0.002)}),
        ("steering bias 0.02 rad", {"input_bias": (0.0, 0.02)}),
        ("input delay δ = 50 ms", {"delay": True}),
    )),
    ("ship_mpfc", ship_mpfc, SHIP, (
        ("nominal", {}),
        ("noise σ = (1 m, 1 m, 0.01 rad, 1e-4 rad/s)",
         {"measurement_noise": (1.0, 1.0, 0.01, 1e-4)}),
        ("rudder bias 0.02 rad", {"input_bias": (0.02,)}),
        ("input delay δ = 60 s", {"delay": True}),
        ("rudder gain K = -0.030 (model -0.036)", {"plant_params": {"K": -0.030}}),
        ("K = -0.030, offset_free", {"plant_params": {"K": -0.030}, "offset_free": True}),
        ("rudder bias 0.02 rad, offset_free (gain model)",
         {"input_bias": (0.02,), "offset_free": True}),
        ("rudder bias 0.02 rad, offset_free, disturbance=offset",
         {"input_bias": (0.02,), "offset_free": True, "disturbance": "offset"}),
    )),
    ("robot_mpfc", robot_mpfc, ROBOT, (
        ("nominal", {}),
        ("noise σ = (0.002 rad, 0.002 rad, 0.02 rad/s, 0.02 rad/s)",
         {"measurement_noise": (0.002, 0.002, 0.02, 0.02)}),
        ("torque bias (20, 20) N m", {"input_bias": (20.0, 20.0)}),
        ("input delay δ = 5 ms", {"delay": True}),
        ("payload 15 kg", {"payload": 15.0}),
        ("payload 15 kg, offset_free", {"payload": 15.0, "offset_free": True}),
        ("torque bias (20, 20) N m, offset_free",
         {"input_bias": (20.0, 20.0), "offset_free": True}),
    )),
)

HEADER = ("| scenario | fault | failed solves | unconverged | θ in domain | end of path at "
          "| final path error | largest over the last window | input / state bound violation "
          "| wall |\n|---|---|---|---|---|---|---|---|---|---|")


def closing_error(name, module, config, result) -> float:
    """The largest path error over the closing window (ship: the Config's, else 1 s)."""
    m, logs = result.metrics, result.logs
    if name == "ship_mpfc":
        return m["max_error_window"]
    pb = module.controller(config).problem
    th = logs["z"][:, 0]
    y = pb.plant.h(logs["x"] + logs["branch_offset"])
    e = np.linalg.norm(y - pb.path(np.clip(th, *pb.path.domain)), axis=1)
    return float(np.max(e[logs["t"] >= logs["t"][-1] - 1.0]))


def row(name, module, base, label, fault) -> str:
    config = module.Config(**base, **fault)
    t0 = time.perf_counter()
    result = module.run(config, progress=False)
    wall = time.perf_counter() - t0
    m, logs = result.metrics, result.logs
    lo, hi = module.controller(config).problem.path.domain
    theta = logs["z"][:, 0]
    inside = bool(np.all(theta >= lo - 1e-6 * (hi - lo)) and np.all(theta <= hi + 1e-6 * (hi - lo)))
    state = m["max_state_violation"]
    if name == "robot_mpfc":
        state = max(0.0, m["max_joint_speed"] - 1.5 * np.pi)
    end = "-" if m["path_end_time"] is None else f"{m['path_end_time']:.2f} s"
    unit = "m" if name != "robot_mpfc" else "rad"
    s = m["solver"]
    error = " (stopped: " + m["error"] + ")" if "error" in m else ""
    return (f"| {name} | {label}{error} | {s['failures']} / {s['samples']} | {s['unconverged']} "
            f"| {'yes' if inside else 'NO'} | {end} | {m['final_path_error']:.3g} {unit} "
            f"| {closing_error(name, module, config, result):.3g} {unit} "
            f"| {m['max_input_violation']:.2g} / {state:.2g} | {wall:.0f} s |")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    info = common.machine()
    lines = []
    for name, module, base, faults in CASES:
        for label, fault in faults:
            lines.append(row(name, module, base, label, fault))
            print(lines[-1], flush=True)
    durations = (f"car {CAR['duration']:g} s from x(0) = (-30, 1, 0); ship "
                 f"{ship_mpfc.Config().duration:g} s from IC 1; robot {ROBOT['duration']:g} s "
                 "from the thesis's start, real-time iterations")
    text = "\n".join([
        f"Reliability under faults (`python benchmarks/reliability.py`, "
        f"{datetime.date.today().isoformat()}). {common.machine_line(info)}.",
        "", f"Runs: {durations}.", "", HEADER, *lines])
    print(text)
    if not args.no_write:
        common.write_section("reliability", text)


if __name__ == "__main__":
    main()
