"""Weights, input offsets and soft bounds: data that make the QP meaningless are refused,
a soft bound the solution misses is reported.

- A weight (Q, R, P of every problem, the end penalties' factors) with an entry above
  1e12, a nonzero diagonal entry lost to rounding, or a condition number above 1e14 on
  the block that must be positive definite is refused with a message naming it
  (`bounds.check_weight`, `check_conditioning`, `check_weight_scalar`).
- ũ outside the input box is refused, naming the entry.
- A soft bound the converged solution misses (unreachable) is converged but not
  success, with the state, the bound and the miss in the message, the status and the
  metrics; the KKT residual and the hard violation do not include it.
"""

from dataclasses import replace

import numpy as np
import pytest

from drake_mpfc.bounds import Box, check_conditioning, check_weight, check_weight_scalar
from drake_mpfc.controllers.setpoint import SetPointNMPC
from drake_mpfc.ocp.sqp import SQPSolver
from drake_mpfc.plants.base import PlantModel
from drake_mpfc.problems import PowerEndPenalty, SetPointProblem, SumOfEndPenalties
from drake_mpfc.problems.end_penalties import quadratic_tracking_end_penalty
from drake_mpfc.problems.set_point import set_point_ocp
from drake_mpfc.scenarios import car_mpfc
from drake_mpfc.scenarios.base import solver_summary


class Integrator(PlantModel):
    """x' = u, |u| <= 1, x >= 10 (soft in the OCP): from x = 0 the bound is out of reach
    within T_p = 1."""

    nx, nu, ny = 1, 1, 1
    state_names, input_names = ("x",), ("u",)
    state_bounds = Box([10.0], [np.inf])
    input_bounds = Box([-1.0], [1.0])

    def f(self, x, u):
        x, u = self.broadcast(x, u)
        return u.copy()

    def jacobians(self, x, u):
        x, u = self.broadcast(x, u)
        shape = x.shape[:-1] + (1, 1)
        return np.zeros(shape), np.ones(shape)


def integrator_problem(**kw):
    args = dict(model=Integrator(), x_s=[10.0], u_s=[0.0], Q=[1.0], R=[1.0], horizon=1.0,
                intervals=10)
    return SetPointProblem(**{**args, **kw})


# --------------------------------------------------------------------------- weights

@pytest.mark.parametrize("W, message", [
    (np.diag([1e13, 1.0]), r"W\[0, 0\] = 1e\+13 exceeds 1e\+12"),
    (np.diag([1.0, 1e-15]), r"W\[1, 1\] = 1e-15 is below"),
    (np.diag([1.0, np.nan]), "W must be finite"),
    (np.diag([1.0, np.inf]), "W must be finite"),
])
def test_weights_out_of_double_precision_are_refused_by_name(W, message):
    with pytest.raises(ValueError, match=message):
        check_weight(W, "W", 2)
    check_weight(np.diag([1e11, 0.0]), "W", 2)  # a zero weight is a weight


def test_conditioning_of_a_definite_block():
    check_conditioning(np.diag([1e6, 1e-6]), "R")
    rot = np.array([[1.0, 1.0], [-1.0, 1.0]]) / np.sqrt(2)
    bad = rot @ np.diag([1e7, 1e-8]) @ rot.T  # no small diagonal entry, κ = 1e15
    with pytest.raises(ValueError, match=r"R on the input has condition number .* > 1e\+14"):
        check_conditioning(bad, "R on the input")
    with pytest.raises(ValueError, match="must be positive definite"):
        check_conditioning(np.diag([1.0, 0.0]), "R")
    with pytest.raises(ValueError, match="exceeds"):
        check_weight_scalar(1e13, "eta")


def test_every_problem_refuses_a_meaningless_weight_naming_it():
    car = car_mpfc.problem(car_mpfc.Config())
    with pytest.raises(ValueError, match=r"Q\[1, 1\] = 1e\+13"):
        replace(car, Q=np.diag([1.0, 1e13, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"R\[0, 0\] = 1e-17 is below"):
        replace(car, R=np.diag([1e-17, 1.0, 1.0]))
    rot = np.array([[1.0, 1.0], [-1.0, 1.0]]) / np.sqrt(2)
    R = np.eye(3)
    R[:2, :2] = rot @ np.diag([1e7, 1e-8]) @ rot.T
    with pytest.raises(ValueError, match="R on the input has condition number"):
        replace(car, R=R)
    with pytest.raises(ValueError, match=r"P\[0, 0\] = 1e\+13"):
        integrator_problem(P=[1e13])
    with pytest.raises(ValueError, match=r"Q\[0, 0\] = inf|Q must be finite"):
        integrator_problem(Q=[np.inf])
    with pytest.raises(ValueError, match=r"eta \(5.12a\) = 1e\+13 exceeds"):
        PowerEndPenalty(1e13, 1)
    with pytest.raises(ValueError, match=r"weights\[1\] = 1e\+13"):
        SumOfEndPenalties([PowerEndPenalty(1.0, 1)] * 2, [1.0, 1e13])
    with pytest.raises(ValueError, match=r"eta \(3.50\)"):
        quadratic_tracking_end_penalty(np.eye(2), 1e13)


def test_tracking_problem_refuses_a_meaningless_weight():
    from drake_mpfc.design.level_sets import design_level_sets
    from drake_mpfc.thesis.cstr import cstr_riccati
    from tests.controllers.test_tracking import make_problem

    riccati = cstr_riccati(dt=1e-2)
    design = (riccati, design_level_sets(riccati))
    with pytest.raises(ValueError, match=r"Q\[0, 0\] = 1e\+13"):
        make_problem(design, Q=np.diag([1e13, 1.0]))
    with pytest.raises(ValueError, match=r"end_penalty_weight η \(3.50\) = 1e\+13"):
        make_problem(design, end_penalty_weight=1e13)


# --------------------------------------------------------------------------- u_offset

def test_an_input_offset_outside_the_input_box_is_refused_naming_the_entry():
    from drake_mpfc.plants.car import CarModel

    box = CarModel().input_bounds
    car = car_mpfc.problem(car_mpfc.Config())
    u = np.array(car.u_offset, dtype=float)
    name = CarModel().input_names[1]
    u[1] = box.upper[1] + 0.1
    with pytest.raises(ValueError, match=rf"u_offset\[{name}\] = .* lies outside the input box"):
        replace(car, u_offset=u)
    replace(car, u_offset=np.clip(u, box.lower, box.upper))  # on the box: accepted


# --------------------------------------------------------------------------- soft bounds

def test_an_unreachable_soft_bound_is_converged_not_success_and_says_so():
    """The KKT point of the penalised OCP stops 9.9 short of x >= 10: its KKT residual
    and hard violation are ~1e-15 (a soft bound is in neither), the soft violation and
    the message say it is missed."""
    sol = SQPSolver(set_point_ocp(integrator_problem())).solve(np.array([0.0]))
    assert sol.converged and not sol.success
    assert sol.kkt_residual < 1e-9 and sol.constraint_violation < 1e-9
    assert sol.soft_miss == pytest.approx(9.9, rel=1e-6)
    assert "soft bound missed: x >= 10 by 9.9 at node 1" in sol.message


def test_a_missed_soft_bound_in_the_status_and_the_metrics():
    ctrl = SetPointNMPC(integrator_problem(), 0.1)
    d = ctrl.solve(np.array([0.0]))
    assert d.status.converged and not d.status.success and not d.status.fallback
    assert d.status.soft_violation == pytest.approx(9.9, rel=1e-6)
    assert "soft bound missed" in d.status.message
    summary = solver_summary([d.status])
    assert summary["soft_bound_misses"] == 1 and summary["solved"] == 0
    assert summary["max_soft_violation"] == pytest.approx(9.9, rel=1e-6)
    ok = ctrl.solve(np.array([10.5]))  # inside: solved, no miss
    assert ok.status.success and ok.status.soft_violation == 0.0
    assert solver_summary([ok.status])["soft_bound_misses"] == 0
