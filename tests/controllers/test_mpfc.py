"""The MPFC controller (5.6)/(5.19) as a Drake system, as an object, and its residual.

Two problems of the thesis: the car of 5.1.4 (state-space MPFC, first-order timing law
θ' = -λθ + v, the zero-path terminal constraint) and the 2-DoF robot of 5.2.2 (output
MPFC with e' in the cost, the integrator chain θ'' = v, joint angles taken modulo 2π,
the terminal region (5.25)); for the residual also the ship of 5.2.3, whose e' is
nonlinear in the state.
The system is run by its own events (the initialisation event at t_0, the periodic one
at t_0 + δ) with its input ports fixed; every output port is read and held to what the
decision it made says, the decision to what the OCP says (inputs in U × V, the
prediction a solution of the augmented system (5.17) from the measured state, E = P at
the end), and the decision to the one of the object face ``solve``. The residual
r = (e, [e'], θ, u - ũ, v) of (5.11)/Remark 5.2 is checked against central differences.
"""

import re
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_mpfc.controllers import mpfc as mpfc_module
from drake_mpfc.controllers.base import Decision
from drake_mpfc.controllers.mpfc import MPFC, box_corners, preference
from drake_mpfc.controllers.status import SolverStatus
from drake_mpfc.ocp.shooting import rk4
from drake_mpfc.ocp.sqp import SQPOptions, SQPStatus
from drake_mpfc.plants.disturbance import InputDisturbanceModel
from drake_mpfc.problems import EllipsoidTerminalRegion, PathErrorResidual, ZeroTerminalConstraint
from drake_mpfc.scenarios import car_mpfc, robot_mpfc, ship_mpfc
from drake_mpfc.testing import assert_jacobian_close, central_differences

OPTIONS = SQPOptions(max_iterations=50)
CONSTRAINT_TOLERANCE = OPTIONS.constraint_tolerance  # a converged SQP's largest violation

# Central differences with step s = 1e-6 max(1, |w|): truncation error O(s^2 |r'''|) ~ 1e-12
# and round-off O(eps |r| / s) ~ 1e-10, relative to the scale of r. 1e-6 of the matrix's
# largest entry leaves a margin of 1e4 over both and still catches a missing term: a
# Taylor term of the path's extension or a p'' θ' is of the order of the entries themselves.
FD_RTOL = 1e-6


# ------------------------------------------------------------------------------ set-up
@pytest.fixture(scope="module")
def problems():
    return {"car": car_mpfc.problem(car_mpfc.Config()),
            "robot": robot_mpfc.problem(robot_mpfc.Config(meshcat=False))}


def measurement(name):
    """(x, z, δ) of a scenario's thesis start (the robot's q2 = 2.43 is off the path's
    2π-branch: the controller moves it, see `MPFC.branch_offset`)."""
    if name == "car":
        c = car_mpfc.Config()
        return np.array(c.x0), np.array([c.theta0]), c.period
    c = robot_mpfc.Config(meshcat=False)
    return np.array(c.x0), np.array([c.theta0, 0.0]), c.period


def initialised(ctrl, x, z):
    """A Simulator of the controller alone, inputs fixed, after its initialisation
    events (the solve of t_0 and the latch of the held inputs)."""
    context = ctrl.CreateDefaultContext()
    ctrl.get_estimated_state_input_port().FixValue(context, x)
    ctrl.get_path_state_input_port().FixValue(context, z)
    simulator = Simulator(ctrl, context)
    simulator.Initialize()
    return simulator


@pytest.fixture(scope="module", params=["car", "robot"])
def run(request, problems):
    """(controller, simulator after t_0, x, z) of one scenario's thesis start."""
    x, z, period = measurement(request.param)
    ctrl = MPFC(problems[request.param], period, OPTIONS)
    return ctrl, initialised(ctrl, x, z), x, z


def outputs(ctrl, context):
    return {name: ctrl.GetOutputPort(name).Eval(context) for name in OUTPUT_PORTS}


def system_block(cls):
    """{"name": ..., "input_ports": [...], "output_ports": [...]} of a class docstring's
    @system ... @endsystem block (the first word of each list item)."""
    text = re.search(r"@system\n(.*?)@endsystem", cls.__doc__, re.S).group(1)
    block, key = {}, None
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("- "):
            block[key].append(line[2:].split()[0])
        elif line.endswith(":"):
            key = line[:-1]
            block[key] = []
        elif ":" in line:
            k, v = line.split(":", 1)
            block[k.strip()] = v.strip()
    return block


INPUT_PORTS = ["estimated_state", "path_state"]
OUTPUT_PORTS = ["control", "virtual_input", "path_parameter", "reference",
                "predicted_trajectory", "solver_status"]


# --------------------------------------------------------------------- ports, by name
def test_ports_are_those_of_the_docstring(problems):
    ctrl = MPFC(problems["car"], 0.05, OPTIONS)
    block = system_block(MPFC)
    assert block["name"] == type(ctrl).__name__
    # The block names the ports, not their indices: the base class declares its own
    # (control, virtual_input, predicted_trajectory, solver_status) before MPFC's.
    inputs = [ctrl.get_input_port(i).get_name() for i in range(ctrl.num_input_ports())]
    outputs = [ctrl.get_output_port(i).get_name() for i in range(ctrl.num_output_ports())]
    assert sorted(inputs + ["estimated_disturbance"]) == sorted(block["input_ports"])
    assert sorted(inputs) == sorted(INPUT_PORTS)
    assert sorted(outputs) == sorted(block["output_ports"]) == sorted(OUTPUT_PORTS)
    # offset-free MPFC: a plant with an input disturbance adds its input
    disturbed = replace(problems["car"], plant=InputDisturbanceModel(problems["car"].plant))
    ctrl = MPFC(disturbed, 0.05, OPTIONS)
    inputs = [ctrl.get_input_port(i).get_name() for i in range(ctrl.num_input_ports())]
    assert sorted(inputs) == sorted(block["input_ports"])


def test_ports_by_name_and_by_accessor_agree(run):
    ctrl, simulator, _, _ = run
    context = simulator.get_context()
    for name in INPUT_PORTS:
        port = getattr(ctrl, f"get_{name}_input_port")()
        assert port.get_index() == ctrl.GetInputPort(name).get_index()
        assert port.get_name() == name
    for name in OUTPUT_PORTS:
        port = getattr(ctrl, f"get_{name}_output_port")()
        by_name = ctrl.GetOutputPort(name)
        assert port.get_index() == by_name.get_index() and port.get_name() == name
        a, b = port.Eval(context), by_name.Eval(context)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a is b  # the same abstract value (the decision, its status)


# ------------------------------------------------------------ the system's outputs
def test_outputs_before_the_first_sample(problems):
    """Default context, no event handled: no decision, θ and p(θ) at the path's start."""
    pb = problems["car"]
    ctrl = MPFC(pb, 0.05, OPTIONS)
    context = ctrl.CreateDefaultContext()
    out = outputs(ctrl, context)
    assert ctrl.decision(context) is None
    assert out["predicted_trajectory"] == () and out["solver_status"] == ()
    theta0 = pb.path.domain[0]
    np.testing.assert_array_equal(out["path_parameter"], [theta0])
    np.testing.assert_array_equal(out["reference"], pb.path(theta0))
    assert out["control"].shape == (pb.plant.nu,) and out["virtual_input"].shape == (1,)


def test_outputs_after_the_first_sample(run):
    ctrl, simulator, x, z = run
    pb, nx, nu = ctrl.problem, ctrl.nx, ctrl.nu
    context = simulator.get_context()
    assert context.get_time() == 0.0
    out = outputs(ctrl, context)
    d = out["predicted_trajectory"]
    # predicted_trajectory: this sample's Decision on the OCP grid, from the measurement
    assert isinstance(d, Decision) and d is ctrl.decision(context) and d.t == 0.0
    N = pb.intervals
    assert d.x_pred.shape == (N + 1, nx + pb.nz) and d.u_pred.shape == (N, nu + 1)
    # measured angles moved by multiples of 2π (to the path's branch), nothing else
    offset, periodic = ctrl.branch_offset(x, z), list(pb.periodic_states)
    turns = offset[periodic] / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.delete(offset, periodic), 0.0)
    # x_pred[0] is (x + 2π k, z); the robot's scaled variables may round it by ~1e-16
    np.testing.assert_allclose(d.x_pred[0], np.r_[x + offset, z], rtol=1e-13, atol=1e-13)
    # solver_status: a converged solve from the thesis's start
    status = out["solver_status"]
    assert isinstance(status, SolverStatus) and status is d.status
    assert status.success and not status.fallback, status.message
    assert status.iterations >= 1 and np.isfinite(status.kkt_residual)
    assert status.kkt_residual == d.solution.kkt_residual
    # control, virtual_input: the decision's first input, in U and V (hard in the QP)
    np.testing.assert_array_equal(out["control"], d.u)
    np.testing.assert_array_equal(out["virtual_input"], d.v)
    np.testing.assert_array_equal(np.r_[d.u, d.v], d.u_pred[0])
    assert np.all(pb.plant.input_bounds.violation(out["control"]) == 0.0)
    lo, hi = pb.v_bounds
    assert lo <= out["virtual_input"][0] <= hi
    # path_parameter: θ of the first node, the path state fed in; reference p(θ)
    np.testing.assert_array_equal(out["path_parameter"], [d.x_pred[0, nx]])
    np.testing.assert_array_equal(out["path_parameter"], z[:1])
    np.testing.assert_array_equal(out["reference"], pb.path(z[0]))


def test_the_prediction_solves_the_ocp(run):
    """The decision's prediction is a plan of (5.6)/(5.19): RK4 of the augmented system
    (5.17) on the OCP grid within the SQP's constraint tolerance, every input in U × V,
    and the end in the terminal set: the car's E = P, x(t + T_p) = p(θ(t + T_p))
    (Corollary 5.1), the robot's region (5.25), (e, e')^T P (e, e') <= c^2 with A_z z <= b_z.
    """
    ctrl, simulator, _, _ = run
    d = ctrl.decision(simulator.get_context())
    ocp, pb, nx = ctrl.ocp, ctrl.problem, ctrl.nx
    steps = np.diff(d.grid)
    defects = d.x_pred[1:] - rk4(ocp.dynamics, d.x_pred[:-1], d.u_pred, steps, ocp.substeps)
    assert np.max(np.abs(defects / ocp.state_scale)) <= CONSTRAINT_TOLERANCE  # scaled, as the SQP
    assert np.all(ocp.input_bounds.violation(d.u_pred) <= 1e-9)
    x_end, z_end = d.x_pred[-1, :nx], d.x_pred[-1, nx:]
    P = pb.path.derivatives(z_end[0], 1)
    e = pb.output_constant_jacobian @ x_end - P[0]
    if isinstance(pb.terminal, ZeroTerminalConstraint):
        assert np.max(np.abs(e)) <= CONSTRAINT_TOLERANCE
    else:
        assert isinstance(pb.terminal, EllipsoidTerminalRegion)
        # e' with the input held at (ũ, 0), as the region is defined
        e_dot = pb.output_constant_jacobian @ pb.plant.f(x_end, pb.u_offset) - P[1] * z_end[1]
        xi = np.r_[e, e_dot]
        T = pb.terminal
        assert np.sqrt(xi @ T.P @ xi) <= T.radius + CONSTRAINT_TOLERANCE
        assert np.all(T.A_z @ z_end <= T.b_z + CONSTRAINT_TOLERANCE)


@pytest.mark.parametrize("theta", [-30.5, 0.2])
def test_reference_is_clipped_to_the_path_domain(problems, theta):
    """A path state outside [θ0, θ1] is refused as a measurement: in a diagram the
    controller falls back and says why; path_parameter reports θ as it is, the reference is
    p at the nearest end of the domain."""
    pb = problems["car"]
    ctrl = MPFC(pb, 0.05, OPTIONS)
    x = pb.path(np.clip(theta, *pb.path.domain))
    simulator = initialised(ctrl, x, [theta])
    out = outputs(ctrl, simulator.get_context())
    assert out["solver_status"].fallback
    assert "outside the path's domain" in out["solver_status"].message
    np.testing.assert_array_equal(out["path_parameter"], [theta])
    end = pb.path.domain[0] if theta < pb.path.domain[0] else pb.path.domain[1]
    np.testing.assert_array_equal(out["reference"], pb.path(end))


# -------------------------------------------------------------- the object face
def test_solve_gives_the_decision_of_the_update(run):
    """solve(x, z) and the initialisation event are the same computation."""
    ctrl, simulator, x, z = run
    ours = ctrl.decision(simulator.get_context())
    d = ctrl.solve(x, z)
    same_decision(d, ours)


def same_decision(d, ours):
    # The same deterministic arithmetic on the same inputs: equal up to the last bits
    # (1e-12 relative), far below any difference a change of the solve would make.
    assert d.t == ours.t and d.status.iterations == ours.status.iterations
    assert d.status.success == ours.status.success
    for a, b in ((d.u, ours.u), (d.v, ours.v), (d.x_pred, ours.x_pred),
                 (d.u_pred, ours.u_pred), (d.grid, ours.grid)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * (1 + np.abs(b).max()))


def test_periodic_update_after_one_period(problems):
    """At t_1 = δ the periodic event solves again, warm-started from the decision of t_0:
    the same as solve(x, z, δ, previous) (unprepared: a prepared first QP is linearised
    at the predicted state, and the converged solution then agrees only to the SQP's
    tolerance, tests/controllers/test_rti_phases.py)."""
    pb = problems["car"]
    x, z, period = measurement("car")
    ctrl = MPFC(pb, period, OPTIONS, prepare=False)
    simulator = initialised(ctrl, x, z)
    first = ctrl.decision(simulator.get_context())
    # Drake handles the updates of t_1 at the start of the step after it: stop inside
    # [t_1, t_2), where the decision of t_1 is held.
    simulator.AdvanceTo(1.5 * period)
    context = simulator.get_context()
    d = ctrl.decision(context)
    assert d.t == pytest.approx(period, abs=1e-15) and d is not first
    assert d.status.success and not d.status.fallback
    np.testing.assert_allclose(d.x_pred[0], np.r_[x, z], rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(ctrl.get_control_output_port().Eval(context), d.u)
    same_decision(ctrl.solve(x, z, t=period, previous=first), d)


# ---------------------------------------------------------------- the residual
def residual_points(pb, n_inside=4, rng=0):
    """Random (x_a, u_a): θ inside the domain and, in the second half, outside it by
    0.3 to 1.5 on either side (more than the differences' step away from an end)."""
    rng = np.random.default_rng(rng)
    pl, nx = pb.plant, pb.nx
    lo, hi = pb.path.domain
    theta = np.r_[rng.uniform(lo + 0.1, hi - 0.1, n_inside),
                  lo - rng.uniform(0.3, 1.5, 2), hi + rng.uniform(0.3, 1.5, 2)]
    n = theta.size
    y = pb.path(np.clip(theta, lo, hi))
    x = np.linalg.lstsq(pb.output_constant_jacobian, y.T, rcond=None)[0].T
    x = x + rng.normal(scale=0.3, size=(n, nx))
    z = np.c_[theta, rng.uniform(0.1, 2.0, (n, pb.nz - 1))]  # θ' > 0 for the chain
    u_box = pl.input_bounds
    u = rng.uniform(0.5 * (u_box.lower + u_box.upper) - 0.4 * (u_box.upper - u_box.lower),
                    0.5 * (u_box.lower + u_box.upper) + 0.4 * (u_box.upper - u_box.lower),
                    (n, pl.nu))
    v = rng.uniform(max(pb.v_bounds[0], -5.0), min(pb.v_bounds[1], 5.0), (n, 1))
    return np.c_[x, z], np.c_[u, v], n_inside


@pytest.fixture(scope="module", params=["car", "robot", "ship"])
def residual(request, problems):
    """The residual of a state-space problem (car) and of two output problems with e'
    (robot: y = q, so C f(x, u) = q' is linear; ship: C f(x, u) is the velocity
    (w cos x3 - L w x4 sin x3, ...), nonlinear in x), and random points."""
    if request.param == "ship":
        pb = ship_mpfc.problem(ship_mpfc.Config())
    else:
        pb = problems[request.param]
    return request.param, PathErrorResidual(pb), residual_points(pb)


def test_residual_size(residual):
    """(e, θ, u - ũ, v) for the state-space car, (e, e', θ, u - ũ, v) with e'."""
    name, res, _ = residual
    pb = res.pb
    assert pb.error_derivative == (name != "car")
    ne = pb.plant.ny * (2 if pb.error_derivative else 1)
    assert res.size == ne + 1 + pb.plant.nu + 1


def test_residual_jacobians_against_central_differences(residual):
    """r_x, r_u of the residual against differences of its first return, also for θ
    outside the domain, where p is extended by its Taylor polynomial at the end (the
    differences are of __call__'s r; `value` is checked against it below)."""
    _, res, (xa, ua, k) = residual
    r, rx, ru = res(xa, ua, None)
    assert r.shape == (xa.shape[0], res.size)
    assert rx.shape == r.shape + (xa.shape[1],) and ru.shape == r.shape + (ua.shape[1],)
    assert_jacobian_close(rx, central_differences(lambda w: res(w, ua, None)[0], xa), FD_RTOL)
    assert_jacobian_close(ru, central_differences(lambda w: res(xa, w, None)[0], ua), FD_RTOL)
    # inside the domain r is the path error itself: e = C x - p(θ); then θ, u - ũ, v
    pb, nx, nu = res.pb, res.pb.nx, res.pb.plant.nu
    e = xa[:k, :nx] @ res.C.T - pb.path(xa[:k, nx])
    np.testing.assert_allclose(r[:k, :res.ny], e, rtol=1e-13, atol=1e-13)
    tail = np.c_[xa[:, nx], ua[:, :nu] - pb.u_offset, ua[:, nu:]]
    np.testing.assert_array_equal(r[:, -(nu + 2):], tail)


def test_residual_value_equals_its_first_return_inside_the_domain(residual):
    _, res, (xa, ua, k) = residual
    # e' from f (value) and from linearize (__call__): the same f up to round-off
    np.testing.assert_allclose(res.value(xa[:k], ua[:k], None), res(xa[:k], ua[:k], None)[0],
                               rtol=1e-12, atol=1e-12)


def test_residual_value_equals_its_first_return_outside_the_domain(residual):
    # the merit (value) and the QP (__call__) extend p beyond [θ0, θ1] by the same polynomial
    _, res, (xa, ua, k) = residual
    np.testing.assert_allclose(res.value(xa[k:], ua[k:], None), res(xa[k:], ua[k:], None)[0],
                               rtol=1e-12, atol=1e-12)


def test_residual_curvature_against_central_differences(residual):
    """curvature(x, u, p, λ) against differences of λ·r_x and λ·r_u: the Hessian of
    Σ_i λ_i r_i in (x_a, u_a).

    `curvature` is the residual's curvature along the path, in (θ, θ'): -p'' for e,
    -p''' θ' and -p'' for e'. It leaves out on purpose the plant's second derivatives in
    e' = C f(x, u) - p'(θ) θ' (Gauss–Newton on those; they would need f's Hessian). So:
    car (no e', r linear in x and u) and robot (C f = q', linear): the whole Hessian is
    compared; ship: the rows and columns of θ, θ' (including their zero coupling to x and
    u) and the u-u block (f is affine in the rudder), while the excluded x-x and x-u
    blocks of C f must be reported as zero (and are not zero in the differences).
    """
    name, res, (xa, ua, _) = residual
    nx = res.pb.nx
    lam = np.random.default_rng(1).normal(size=(xa.shape[0], res.size))
    Hxx, Hxu, Huu = res.curvature(xa, ua, None, lam)
    assert Hxx.shape == (xa.shape[0], xa.shape[1], xa.shape[1])
    assert Hxu.shape == (xa.shape[0], xa.shape[1], ua.shape[1])
    assert Huu.shape == (xa.shape[0], ua.shape[1], ua.shape[1])

    def lam_r(x, u, which):
        return np.einsum("ni,nij->nj", lam, res(x, u, None)[which])

    Hxx_fd = central_differences(lambda w: lam_r(w, ua, 1), xa)
    Hxu_fd = central_differences(lambda w: lam_r(xa, w, 1), ua)
    Huu_fd = central_differences(lambda w: lam_r(xa, w, 2), ua)
    # Most entries vanish: hold all to FD_RTOL of the largest entry of the θ, θ' block.
    largest = np.abs(Hxx_fd[:, nx:, nx:]).max()
    assert largest > 0  # there is a curvature along the path to compare
    atol = FD_RTOL * largest
    np.testing.assert_allclose(Hxx[:, nx:, :], Hxx_fd[:, nx:, :], rtol=0, atol=atol)
    np.testing.assert_allclose(Hxx[:, :, nx:], Hxx_fd[:, :, nx:], rtol=0, atol=atol)
    np.testing.assert_allclose(Hxu[:, nx:, :], Hxu_fd[:, nx:, :], rtol=0, atol=atol)
    np.testing.assert_allclose(Huu, Huu_fd, rtol=0, atol=atol)
    if name == "ship":
        np.testing.assert_array_equal(Hxx[:, :nx, :nx], 0.0)  # Gauss–Newton on C f
        np.testing.assert_array_equal(Hxu[:, :nx, :], 0.0)
        assert np.abs(Hxx_fd[:, :nx, :nx]).max() > 1e3 * atol  # ... which is curved there
    else:
        np.testing.assert_allclose(Hxx, Hxx_fd, rtol=0, atol=atol)
        np.testing.assert_allclose(Hxu, Hxu_fd, rtol=0, atol=atol)


# ---------------------------------------------------------------- bad input
def test_malformed_measurements_are_refused_naming_the_port(problems):
    pb = problems["car"]
    ctrl = MPFC(pb, 0.05, OPTIONS)
    x, z, _ = measurement("car")
    with pytest.raises(ValueError, match="estimated_state must have 3 entries"):
        ctrl.solve(x[:2], z)
    with pytest.raises(ValueError, match="path_state must have 1 entries"):
        ctrl.solve(x, [z[0], 0.0])
    with pytest.raises(ValueError, match="estimated_state must be finite"):
        ctrl.solve(np.r_[x[:2], np.nan], z)
    with pytest.raises(ValueError, match="path_state must be finite"):
        ctrl.solve(x, [np.nan])


def test_nan_measurement_in_the_system_falls_back(problems):
    """Inside a simulation a NaN is not raised: the terminal law is applied (there is no
    previous decision), hold ũ, v = 0 clipped into V, and the status names the port."""
    pb = problems["car"]
    ctrl = MPFC(pb, 0.05, OPTIONS)
    x, z, _ = measurement("car")
    out = outputs(ctrl, initialised(ctrl, np.r_[x[:2], np.nan], z).get_context())
    status = out["solver_status"]
    assert status.fallback and not status.success
    assert "estimated_state" in status.message and "terminal law" in status.message
    np.testing.assert_array_equal(out["control"], pb.u_offset)
    np.testing.assert_array_equal(out["virtual_input"], [np.clip(0.0, *pb.v_bounds)])


def test_path_state_outside_the_domain_and_bad_time_are_refused(problems):
    pb = problems["car"]
    ctrl = MPFC(pb, 0.05, OPTIONS)
    lo, hi = pb.path.domain
    x = pb.path(lo)
    with pytest.raises(ValueError, match=r"θ = 0.001 lies outside the path's domain"):
        ctrl.solve(x, [hi + 1e-3])
    with pytest.raises(ValueError, match="outside the path's domain"):
        ctrl.solve(x, [lo - 1.0])
    ctrl.solve(x, [lo - 1e-7])  # within 1e-6 of the domain's length: accepted
    for t in (np.nan, np.inf):
        with pytest.raises(ValueError, match="t must be finite"):
            ctrl.solve(x, [lo], t=t)


def test_period_longer_than_the_horizon_is_refused(problems):
    pb = problems["car"]
    with pytest.raises(ValueError, match="exceeds the horizon"):
        MPFC(pb, 1.5 * pb.horizon, OPTIONS)
    assert MPFC(pb, pb.horizon, OPTIONS).period == pb.horizon  # δ = T_p is allowed


# ------------------------------------------------------------------------- multistart
FAR = (np.array([-20.0, 5.0, 1.5]), np.array([-18.340249828992015]))
"""The car 5 m off the path facing away from it, θ(0) its minimum-distance point (5.7)."""


def test_box_corners_pull_the_boxed_inputs_inside():
    corners = box_corners([0.6, -0.03, 7.0], [0.0, -0.63, -np.inf], [6.0, 0.63, np.inf])
    np.testing.assert_allclose(corners, [[0.6, -0.504, 7.0], [0.6, 0.504, 7.0],
                                         [5.4, -0.504, 7.0], [5.4, 0.504, 7.0]])
    many = box_corners(np.zeros(4), -np.ones(4), np.ones(4))  # 2 n, not 2^n
    np.testing.assert_allclose(many, np.kron(np.eye(4), [[-0.8], [0.8]]))
    assert box_corners([1.0], [-np.inf], [np.inf]) == []


def test_preference_orders_plans_then_feasibility_then_objective():
    def sol(status, violation, objective):
        return SimpleNamespace(status=status, constraint_violation=violation,
                               tolerance=1e-7, objective=objective)

    plans = [sol(SQPStatus.QP_FAILED, 0.0, 0.0), sol(SQPStatus.INFEASIBLE, 3.0, 1.0),
             sol(SQPStatus.INFEASIBLE, 2.0, 9.0), sol(SQPStatus.MAX_ITERATIONS, 0.0, 5.0),
             sol(SQPStatus.CONVERGED, 1e-9, 4.0)]
    order = sorted(range(len(plans)), key=lambda i: preference(plans[i]))
    assert order == [4, 3, 2, 1, 0]


def test_multistart_guesses_are_rollouts_from_the_measurement(problems):
    pb = problems["car"]
    one = MPFC(pb, 0.05, OPTIONS)
    several = MPFC(pb, 0.05, OPTIONS, multistart=True)
    xa0 = np.r_[FAR[0], FAR[1]]
    assert len(one._cold_starts(xa0, None)) == 1
    guesses = several._cold_starts(xa0, None)
    assert len(guesses) == 5  # the cold start and the 4 corners of (u1, u2)
    np.testing.assert_array_equal(guesses[0][1], one._cold_start(xa0, None)[1])
    box = several.ocp.input_bounds
    for x, u in guesses:
        np.testing.assert_array_equal(x[0], xa0)
        assert np.all((u >= box.lower) & (u <= box.upper))
        np.testing.assert_allclose(x[1:], rk4(several.ocp.dynamics, x[:-1], u,
                                              several.ocp.step, several.ocp.substeps),
                                   rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="multistart"):
        MPFC(pb, 0.05, OPTIONS, multistart="yes")


def test_multistart_drops_a_guess_whose_rollout_leaves_the_finite_range(problems,
                                                                        monkeypatch):
    real = mpfc_module.simulate

    def overflowing(dynamics, x0, u, h, substeps):  # full speed "overflows"
        x = real(dynamics, x0, u, h, substeps)
        return np.full_like(x, np.nan) if u[0, 0] > 5.0 else x

    monkeypatch.setattr(mpfc_module, "simulate", overflowing)
    ctrl = MPFC(problems["car"], 0.05, OPTIONS, multistart=True)
    guesses = ctrl._cold_starts(np.r_[FAR[0], FAR[1]], None)
    assert len(guesses) == 3 and all(np.isfinite(x).all() for x, _ in guesses)
    d = ctrl.solve(*FAR, 0.0, None)  # from the guesses left, no exception
    assert d.solution is not None


def test_multistart_turns_the_car_the_cold_start_leaves_at_rest(problems):
    """At rest facing away from the path is a local minimum (u1 >= 0 active, steering
    moves nothing at u1 = 0): the cold start's first plan stays there; a corner's
    turns (heading past π/2, towards the path) with a smaller terminal violation."""
    pb = problems["car"]
    rest = MPFC(pb, 0.05, OPTIONS).solve(*FAR, 0.0, None)
    turn = MPFC(pb, 0.05, OPTIONS, multistart=True).solve(*FAR, 0.0, None)
    assert np.abs(rest.x_pred[:, :3] - FAR[0]).max() < 1e-3
    assert abs(turn.x_pred[-1, 2] - FAR[0][2]) > np.pi / 2
    assert turn.u[0] > 1.0  # driving
    assert (turn.solution.constraint_violation
            < rest.solution.constraint_violation - 1.0)
    assert turn.status.solve_time > rest.status.solve_time  # it took them all


def test_multistart_continues_its_best_guess_to_convergence(problems, monkeypatch):
    """Each guess stopped after 2 iterations: the best goes on and reaches the cold
    start's optimum from the thesis's start (where every guess converges)."""
    x, z, period = measurement("car")
    cold = MPFC(problems["car"], period, OPTIONS).solve(x, z, 0.0, None)
    monkeypatch.setattr(mpfc_module, "MULTISTART_ITERATIONS", 2)
    d = MPFC(problems["car"], period, OPTIONS, multistart=True).solve(x, z, 0.0, None)
    assert cold.status.outcome is d.status.outcome is SQPStatus.CONVERGED
    assert d.status.iterations > 2  # its own, after the guesses' 2
    assert d.solution.objective == pytest.approx(cold.solution.objective, rel=1e-9)
