"""Bring your own plant: a unicycle with acceleration inputs, written in a few symbolic lines.

The plant x = (px, py, ψ, v), u = (a, ω), x' = (v cos ψ, v sin ψ, ω, a) is given as
`pydrake.symbolic` expressions; `SymbolicPlantModel` generates everything the MPFC needs
(f, Jacobians, y' and second-order terms). The output MPFC (5.19) with the timing law
θ'' = v and e' in the cost steers y = (px, py) along a spline through a few waypoints,
from a start off the path, until θ reaches the end of the path.

    python examples/own_plant.py --out out/own_plant
"""

import argparse
from pathlib import Path

import numpy as np
from pydrake.symbolic import Variable, cos, sin
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

import drake_mpfc as dm
from drake_mpfc.scenarios import AddPathFollowingLoop, write_metrics
from drake_mpfc.scenarios.path_following import collect_logs, path_following_metrics
from drake_mpfc.viz.plots import save, subplots


def unicycle():
    """x = (px, py, ψ, v), u = (a, ω): x' = (v cos ψ, v sin ψ, ω, a), y = (px, py)."""
    px, py, psi, v = x = np.array([Variable(n) for n in ("px", "py", "psi", "v")])
    a, omega = u = np.array([Variable("a"), Variable("omega")])
    return dm.SymbolicPlantModel(
        x, u, f=[v * cos(psi), v * sin(psi), omega, a], h=[px, py],
        state_bounds=([-np.inf, -np.inf, -np.inf, 0.0], [np.inf, np.inf, np.inf, 1.5]),  # v
        input_bounds=([-1.0, -1.5], [1.0, 1.5]), name="unicycle")  # |a| <= 1, |ω| <= 1.5


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=8.0, help="simulated time [s]")
    parser.add_argument("--out", type=Path, default=Path("out/own_plant"), metavar="DIR",
                        help="output folder (default: out/own_plant)")
    args = parser.parse_args(argv)

    model = unicycle()
    path = dm.SplinePath([[0, 0], [1.5, 1], [3, 0.5], [4.5, -0.5], [6, 0]])  # θ in [-L, 0]
    problem = dm.MPFCProblem(
        plant=model, path=path, timing=dm.IntegratorChainTimingLaw(2),      # θ'' = v
        Q=np.diag([1e3, 1e3, 1.0, 1.0, 0.5]), R=np.diag([0.1, 0.1, 0.1]),  # (e, e', θ), (u, v)
        error_derivative=True, horizon=2.0, intervals=20, v_bounds=(-2.0, 2.0),
        periodic_states=(2,))                                              # ψ is an angle

    builder = DiagramBuilder()
    # At rest 0.8 m beside the path.
    plant = builder.AddNamedSystem("unicycle", model.system(x0=[0.0, -0.8, 0.0, 0.0]))
    # The timing law, the MPFC (a sample every 0.1 s) and loggers of x, z, u, v, decisions.
    loop = AddPathFollowingLoop(builder, plant.get_state_output_port(),
                                plant.get_control_input_port(), dm.MPFC(problem, period=0.1),
                                z0=[path.domain[0], 0.0])                  # z = (θ, θ')
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(args.duration)

    logs = collect_logs(loop, simulator.get_context())
    metrics = path_following_metrics("own_plant", loop.controller, logs)
    solver, end = metrics["solver"], metrics["path_end_time"]
    print(f"unicycle after {metrics['sim_time']:g} s:\n"
          f"  final path error |y - p(θ)| = {metrics['final_path_error']:.2e} m\n"
          f"  θ at the end = {metrics['theta_final']:.4f} of [{path.domain[0]:.2f}, 0]"
          + (f", end of the path reached at t = {end:.2f} s\n" if end is not None else "\n")
          + f"  min θ' = {metrics['min_theta_dot']:.3g}\n"
          f"  input bounds held at every sample: {metrics['max_input_violation'] == 0.0}\n"
          f"  solver: {solver['samples']} samples, {solver['failures']} failures, "
          f"median {solver['solve_ms_median']:.0f} ms")
    write_metrics(metrics, args.out)
    figure = draw(path, logs, args.out)
    print(f"  metrics.json and {figure.name} in {args.out}")
    return {"metrics": metrics, "logs": logs, "problem": problem}


def draw(path, logs, out_dir) -> Path:
    """The path and the trajectory in the plane; the path error; θ, θ' and the speed v."""
    fig, (plane, error, timing) = subplots(1, 3, figsize=(14, 4))
    t, x, z = logs["t"], logs["x"], logs["z"]
    p = path(np.linspace(*path.domain, 400))
    plane.plot(p[:, 0], p[:, 1], "k--", label="path p(θ)")
    plane.plot(*path.waypoints.T, "ko", ms=4)
    plane.plot(x[:, 0], x[:, 1], label="unicycle (px, py)")
    plane.set(xlabel="px [m]", ylabel="py [m]", aspect="equal", adjustable="datalim")
    plane.legend()
    e = np.linalg.norm(x[:, :2] - path(np.clip(z[:, 0], *path.domain)), axis=1)
    error.semilogy(t, np.maximum(e, 1e-6))
    error.set(xlabel="t [s]", ylabel="|y - p(θ)| [m]")
    for k, label in ((0, "θ"), (1, "θ'")):
        timing.plot(t, z[:, k], label=label)
    timing.plot(t, x[:, 3], label="v [m/s]")
    timing.set(xlabel="t [s]")
    timing.legend()
    return save(fig, out_dir, "own_plant")


if __name__ == "__main__":
    main()
