"""The disturbance models of offset-free MPFC and the EKF of (x, d) (`DisturbanceEstimator`).

- `InputDisturbanceModel`: f(x, u + d) or f(x, u ∘ (1 + d)) with exact Jacobians;
  `input_for` inverts w(u, d); `AugmentedDisturbanceModel`'s Jacobians in d.
- The EKF recovers a constant offset and a constant gain from the measured state alone
  (observable: ∂f/∂u has full column rank), and its output at t_j is the estimate of t_j.
- The MPFC has the input ``estimated_disturbance`` only for a disturbed plant; its OCP
  predicts with the d set.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_mpfc.controllers.estimator import DisturbanceEstimator
from drake_mpfc.plants import check_jacobians
from drake_mpfc.plants.disturbance import AugmentedDisturbanceModel, InputDisturbanceModel
from drake_mpfc.plants.ship import Ship, ShipModel, ShipParameters
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel
from drake_mpfc.scenarios import robot_mpfc, ship_mpfc

SHIP_STD = dict(measurement_std=[0.1, 0.1, 1e-3, 1e-5], process_std=[0.1, 0.1, 1e-3, 1e-5])


@pytest.mark.parametrize("gain", [False, True])
def test_disturbance_models_have_exact_jacobians(gain):
    arm = InputDisturbanceModel(TwoLinkArmModel(), gain=gain)
    arm.disturbance = [30.0, -0.2] if not gain else [0.1, -0.2]
    check_jacobians(arm)
    check_jacobians(AugmentedDisturbanceModel(TwoLinkArmModel(), gain=gain))
    x, u = np.array([0.3, -0.7, 0.5, 0.1]), np.array([100.0, -50.0])
    w = u * np.array([1.1, 1.0]) if gain else u + np.array([30.0, 0.0])
    arm.disturbance = [0.1, 0.0] if gain else [30.0, 0.0]
    np.testing.assert_allclose(arm.f(x, u), TwoLinkArmModel().f(x, w))
    np.testing.assert_allclose(arm.input_for(w), u)  # w(input_for(w), d) = w
    with pytest.raises(ValueError, match="disturbance"):
        arm.disturbance = [np.nan, 0.0]


def _open_loop(gain, true_params, u, duration=200.0):
    """The ship (true parameters) under a constant rudder, observed by the EKF of the
    nominal model; returns the estimate at ``duration``."""
    b = DiagramBuilder()
    ship = b.AddSystem(Ship(ShipModel(true_params), x0=[0.0, 0.0, 0.0, 0.0]))
    src = b.AddSystem(ConstantVectorSource([u]))
    est = b.AddSystem(DisturbanceEstimator(ShipModel(), 20.0, disturbance_std=[0.01],
                                           substeps=4, gain=gain, **SHIP_STD))
    b.Connect(src.get_output_port(), ship.get_control_input_port())
    b.Connect(src.get_output_port(), est.get_control_input_port())
    b.Connect(ship.get_state_output_port(), est.get_measurement_input_port())
    diagram = b.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(duration)
    context = sim.get_context()
    started, xi, _ = est.stored(est.GetMyContextFromRoot(context))
    x_true = ship.GetMyContextFromRoot(context).get_continuous_state_vector().CopyToVector()
    return started, xi, x_true, est, context


def test_the_ekf_recovers_a_rudder_offset_and_a_rudder_gain():
    # K = -0.030 against the model's -0.036: the plant's rudder is 5/6 of the model's.
    # As a gain d = K / K_nom - 1 = -1/6; as an offset under u = 0.3, d = (5/6 - 1) 0.3.
    true = ShipParameters(K=-0.030)
    started, xi, x_true, est, ctx = _open_loop(True, true, 0.3)
    assert started
    assert xi[4] == pytest.approx(-1.0 / 6.0, abs=1e-6)
    # the output at an instant t_j is the estimate of t_j, the state holds that of
    # t_{j-1}: at 200 s (an instant whose update Drake handles at the next step) the
    # output is the state of 200 s, the stored estimate the one of 180 s (200 m behind)
    out = est.get_estimated_state_output_port().Eval(est.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(out, x_true, rtol=1e-6, atol=1e-6)
    assert np.abs(xi[:2] - x_true[:2]).max() > 100.0
    d = est.get_estimated_disturbance_output_port().Eval(est.GetMyContextFromRoot(ctx))
    assert d[0] == pytest.approx(-1.0 / 6.0, abs=1e-6)
    _, xi, _, _, _ = _open_loop(False, true, 0.3)
    assert xi[4] == pytest.approx(-0.3 / 6.0, abs=1e-6)


def test_the_estimator_refuses_bad_tunings():
    with pytest.raises(ValueError, match="measurement_std"):
        DisturbanceEstimator(ShipModel(), 20.0, [0.1, 0.1, 0.0, 1e-5], [0.1] * 4, [0.01])
    with pytest.raises(ValueError, match="disturbance_std"):
        DisturbanceEstimator(ShipModel(), 20.0, [0.1] * 4, [0.1] * 4, [-0.01])
    with pytest.raises(ValueError, match="period"):
        DisturbanceEstimator(ShipModel(), 0.0, [0.1] * 4, [0.1] * 4, [0.01])


def test_the_mpfc_reads_the_disturbance_only_for_a_disturbed_plant():
    nominal = ship_mpfc.controller(ship_mpfc.Config())
    assert nominal.get_estimated_disturbance_input_port() is None
    with pytest.raises(TypeError, match="InputDisturbanceModel"):
        nominal.set_disturbance([0.1])
    ctrl = ship_mpfc.controller(ship_mpfc.Config(offset_free=True))
    assert ctrl.get_estimated_disturbance_input_port().size() == 1
    ctrl.set_disturbance([-1.0 / 6.0])
    # the OCP's dynamics are the disturbed model's: the rudder acts with 5/6 of K
    x, u = np.array([0.0, 0.0, 0.3, 0.01]), np.array([0.4, 0.0])
    xa = np.r_[x, 100.0, 5.0]
    truth = ShipModel(ShipParameters(K=-0.030)).f(x, u[:1])
    np.testing.assert_allclose(ctrl.ocp.dynamics.f(xa, u)[:4], truth, rtol=1e-12)
    # the arm's cost moves ũ with a torque offset: u - ũ is zero at the input that
    # gives the nominal steady torque
    arm = robot_mpfc.controller(robot_mpfc.Config(offset_free=True))
    arm.set_disturbance([70.0, 140.0])
    np.testing.assert_allclose(arm.problem.input_reference, arm.problem.u_offset - [70, 140])


@pytest.mark.parametrize("case", ["car", "robot", "robot_offset_free"])
def test_the_set_point_at_the_path_end_is_a_steady_state(case):
    """The OCP at θ = θ1 (`MPFC.end_solver`; the car's own set-point OCP, the robot's one
    OCP) targets (p(θ1), ũ): the augmented dynamics vanish there, f(x_s, ũ) = 0 and
    l(z_s, 0) = 0, and the stage residual's path error and input entries are zero. With
    offset-free MPFC ũ is the input the disturbed model turns into the nominal one."""
    from drake_mpfc.scenarios import car_mpfc

    if case == "car":
        ctrl = car_mpfc.controller(car_mpfc.Config())
        assert ctrl.end_ocp_differs
        x_s = ctrl.problem.path(0.0)
    else:
        ctrl = robot_mpfc.controller(robot_mpfc.Config(offset_free=case != "robot"))
        x_s = np.r_[ctrl.problem.path(0.0), 0.0, 0.0]
        if case == "robot_offset_free":
            ctrl.set_disturbance([70.0, 140.0])
    pb, ocp = ctrl.problem, ctrl.end_solver.ocp
    theta1 = pb.path.domain[1]
    xa = np.r_[x_s, theta1, np.zeros(pb.nz - 1)]
    ua = np.r_[pb.input_reference, 0.0]
    f = ocp.dynamics.f(xa, ua)
    scale = np.abs(pb.plant.f(x_s, pb.input_reference + 1.0)).max()  # f off the set point
    assert scale > 1e-3
    assert np.abs(f).max() <= 1e-12 * max(1.0, scale)
    r, _, _ = ocp.stage_cost.residual(xa[None, :], ua[None, :], None)
    ny, nu = pb.plant.ny, pb.plant.nu
    ne = ny * (2 if pb.error_derivative else 1)
    assert np.abs(r[0, :ne]).max() <= 1e-12           # e (and e') = 0
    assert np.abs(r[0, ne + 1:ne + 2 + nu]).max() == 0  # u - ũ = 0, v = 0
