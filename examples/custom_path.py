"""Your own diagram: the car (5.13) follows a spline through your waypoints with the MPFC.

`dm.LogLoop` logs the loop; with ``--out DIR`` the standard figures (`plot_loop`) and the
MeshCat playback (`publish_car_run`: path, trace, car, reference, t and θ) are written
into DIR (loop_*.png, meshcat.html).

    python examples/custom_path.py --duration 5
    python examples/custom_path.py --duration 8 --out out/custom_path
"""

import argparse
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

import drake_mpfc as dm
from drake_mpfc.plants import Car, CarModel


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated time [s]")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="write the figures and meshcat.html into DIR")
    args = parser.parse_args(argv)

    # Waypoints in the car's state space (x1, x2, heading x3), the heading along the
    # waypoints; the spline's θ is the chord length, from -L to 0 at the last waypoint.
    xy = np.array([[-20, 0], [-16, 2], [-12, 3], [-8, 1], [-4, -1], [0, 0]], dtype=float)
    heading = np.arctan2(np.gradient(xy[:, 1]), np.gradient(xy[:, 0]))
    path = dm.SplinePath(np.column_stack([xy, heading]))

    problem = dm.MPFCProblem(
        plant=CarModel(), path=path, timing=dm.FirstOrderTimingLaw(1e-3),  # θ' = -λθ + v
        Q=np.diag([8e4, 8e5, 8e4, 0.5]), R=np.diag([10.0, 10.0, 1.0]),  # (x - p(θ), θ), (u, v)
        horizon=1.0, intervals=20, v_bounds=(0.0, 6.0), terminal=dm.ZeroTerminalConstraint(),
        end_penalty=dm.PowerEndPenalty(1900.0, 1))          # E1(θ) = -1900 θ (5.12b)

    builder = DiagramBuilder()
    car = builder.AddNamedSystem("car", Car(x0=[-20.0, 1.0, 0.0]))
    timing = builder.AddNamedSystem("timing_law", dm.TimingLawSystem(problem.timing,
                                                                     [path.domain[0]]))
    mpfc = builder.AddNamedSystem("mpfc", dm.MPFC(problem, period=0.05))
    builder.Connect(car.get_state_output_port(), mpfc.get_estimated_state_input_port())
    builder.Connect(timing.get_z_output_port(), mpfc.get_path_state_input_port())
    builder.Connect(mpfc.get_control_output_port(), car.get_control_input_port())
    builder.Connect(mpfc.get_virtual_input_output_port(), timing.get_v_input_port())
    log = dm.LogLoop(builder, mpfc)  # x, z, u, v and the decisions, read after the run
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(args.duration)
    logs = log.logs(simulator)
    x, theta, error = logs["x"][-1], logs["z"][-1, 0], float(logs["path_error"][-1])
    print(f"t = {args.duration:g} s: car at {np.round(x, 3)}, θ = {theta:.3f} "
          f"of [{path.domain[0]:.2f}, 0], |x - p(θ)| = {error:.4f}")
    if args.out is not None:
        from pydrake.geometry import Meshcat

        from drake_mpfc.viz import plot_loop, publish_car_run

        plot_loop(logs, input_bounds=problem.plant.input_bounds,
                  virtual_input_bounds=problem.v_bounds, period=mpfc.period, out_dir=args.out)
        publish_car_run(Meshcat(), path, logs, out=args.out, title="car on your spline")
        print(f"figures and meshcat.html in {args.out}")
    return {"x": x, "theta": float(theta), "path_error": error, "path": path, "logs": logs}


if __name__ == "__main__":
    main()
