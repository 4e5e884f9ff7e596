"""Why the robot's SQP needs 3-6 QPs a sample in the transient: the PSD projection of
the node Hessians along the path.

The closed loop of `robot_mpfc.py` (δ = 5 ms, SQP to 1e-8) is run to a sample in the
transient (default 52, the path error still large); that sample's OCP is then solved
from the same warm start with three Hessians of the stage cost, printing each SQP
iteration's step (scaled, largest entry), the ratio of successive steps (the
contraction rate), and the most negative eigenvalue of the node blocks before
projection:

- ``projected`` (the library's): Gauss–Newton plus the residuals' curvature, each node's
  block projected onto the PSD cone (Clarabel needs a convex QP);
- ``gauss-newton``: the residuals' curvature left out (a PSD block as it is);
- ``unprojected``: Gauss–Newton plus the curvature with the blocks left indefinite. A
  diagnostic only: Clarabel's interior point assumes a PSD Hessian, and solved these
  QPs only because the indefinite part is small and lies along the path, where the
  shooting rows couple the nodes.

The curvature -2h (W e)·p''(θ) along the path is of the size of the whole curvature
there (2h times the θ weight 5 = 0.25), so the projection, which removes only
eigenvalues of -0.25 out of 2.4e4, changes the Hessian most where the problem is
flattest, and the SQP converges linearly.

    python benchmarks/repro/robot_sqp_convergence_rate.py [--sample 52]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import robot_mpfc as rb  # noqa: E402

from drake_mpfc.ocp import sqp  # noqa: E402
from drake_mpfc.ocp.shooting import rk4  # noqa: E402
from drake_mpfc.ocp.sqp import SQPOptions  # noqa: E402


def _symmetric(H, floor=0.0):
    return 0.5 * (H + np.swapaxes(H, -1, -2))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sample", type=int, default=52)
    ap.add_argument("--tolerance", type=float, default=1e-8)
    args = ap.parse_args(argv)
    rp = rb.load_peer().robot_problem()
    # each sample from its measurement (unprepared): the same start for every Hessian
    ctrl = rp.controller(SQPOptions(max_iterations=200, tolerance=args.tolerance), rb.PERIOD,
                         prepare=False)
    xa, previous = np.r_[rp.x0, rp.z0], None
    for k in range(args.sample):
        previous = ctrl.solve(xa[:4], xa[4:], k * rb.PERIOD, previous)
        xa = rk4(ctrl.ocp.dynamics, xa, np.r_[previous.u, previous.v], rb.PERIOD, 5)
    t = args.sample * rb.PERIOD
    cost = ctrl.solver.ocp.stage_cost
    curvature, project = cost.curvature, ctrl.solver._project_nodes
    lowest = []

    def watched(H, floor=0.0):
        lowest.append(float(np.linalg.eigvalsh(_symmetric(H)).min()))
        return project(H, floor)

    variants = {"projected": (curvature, watched), "gauss-newton": (None, sqp._project_psd),
                "unprojected": (curvature, _symmetric)}
    first = None
    try:
        for name, (curv, proj) in variants.items():
            object.__setattr__(cost, "curvature", curv)
            ctrl.solver._project_nodes = proj
            d = ctrl.solve(xa[:4], xa[4:], t, previous)
            s = d.solution
            steps = [h["step"] for h in s.history]
            rates = [b / a for a, b in zip(steps, steps[1:]) if a > 0]
            first = d if first is None else first
            du = np.max(np.abs(d.u_pred - first.u_pred) / np.array([8000.0, 8000.0, 100.0]))
            print(f"{name:>13}: {s.status.value}, {s.iterations} QPs, objective "
                  f"{s.objective:.12g}, max |Δu| / range to projected {du:.1e}")
            print(f"{'':>15}steps {' '.join(f'{x:.1e}' for x in steps)}")
            print(f"{'':>15}rates {' '.join(f'{x:.2f}' for x in rates[1:])}")
    finally:
        object.__setattr__(cost, "curvature", curvature)
        ctrl.solver._project_nodes = project
    print(f"most negative eigenvalue of a node block before projection: {min(lowest):.3g} "
          f"(θ weight 5: 2h·5 = {2 * ctrl.ocp.step * 5:.3g})")


if __name__ == "__main__":
    main()
