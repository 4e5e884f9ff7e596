"""Timing laws: models against finite differences, LeafSystems against closed forms."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_mpfc.timing import (
    FirstOrderTimingLaw,
    IntegratorChainTimingLaw,
    LinearTimingLaw,
    TimingLawSystem,
)

LAWS = [FirstOrderTimingLaw(), FirstOrderTimingLaw(lam=0.3), IntegratorChainTimingLaw(1),
        IntegratorChainTimingLaw(2), IntegratorChainTimingLaw(3)]


def finite_difference_jacobians(law, z, v, eps=1e-6):
    A = np.zeros((law.nz, law.nz))
    B = np.zeros((law.nz, 1))
    for i in range(law.nz):
        dz = np.zeros(law.nz)
        dz[i] = eps
        A[:, i] = (law.f(z + dz, v) - law.f(z - dz, v)) / (2 * eps)
    B[:, 0] = (law.f(z, v + eps) - law.f(z, v - eps)) / (2 * eps)
    return A, B


@pytest.mark.parametrize("law", LAWS, ids=repr)
def test_timing_law_jacobians_match_finite_differences(law):
    rng = np.random.default_rng(0)
    z = rng.normal(size=(7, law.nz))
    v = rng.normal(size=(7, 1))
    A, B = law.jacobians(z, v)
    assert A.shape == (7, law.nz, law.nz) and B.shape == (7, law.nz, 1)
    for k in range(7):
        A_fd, B_fd = finite_difference_jacobians(law, z[k], v[k])
        np.testing.assert_allclose(A[k], A_fd, atol=1e-8)
        np.testing.assert_allclose(B[k], B_fd, atol=1e-8)


@pytest.mark.parametrize("law", LAWS, ids=repr)
def test_timing_law_f_is_vectorised_over_leading_axes(law):
    rng = np.random.default_rng(1)
    z = rng.normal(size=(3, 4, law.nz))
    v = rng.normal(size=(3, 4, 1))
    f = law.f(z, v)
    assert f.shape == (3, 4, law.nz)
    np.testing.assert_allclose(f[2, 1], law.f(z[2, 1], v[2, 1]))
    # A single input broadcast against many states.
    assert law.f(z, v[0, 0]).shape == (3, 4, law.nz)
    np.testing.assert_array_equal(law.theta(z), z[..., 0])


def test_first_order_law_values():
    law = FirstOrderTimingLaw(lam=1e-3)
    assert law.nz == 1 and law.nv == 1
    np.testing.assert_allclose(law.f([-30.0], [2.0]), [0.03 + 2.0])
    np.testing.assert_allclose(law.g(-30.0, 0.0), 0.03)
    np.testing.assert_allclose(law.A, [[-1e-3]])
    np.testing.assert_allclose(law.B, [[1.0]])


def test_integrator_chain_is_brunovsky():
    law = IntegratorChainTimingLaw(3)
    np.testing.assert_array_equal(law.A, [[0, 1, 0], [0, 0, 1], [0, 0, 0]])
    np.testing.assert_array_equal(law.B, [[0], [0], [1]])
    np.testing.assert_array_equal(law.C, [[1, 0, 0]])
    assert law.state_names == ("theta", "theta_dot", "theta_ddot")
    np.testing.assert_allclose(law.f([1.0, 2.0, 3.0], [4.0]), [2.0, 3.0, 4.0])
    with pytest.raises(ValueError):
        law.A[0, 0] = 1.0  # read-only


def test_state_bounds_are_the_forward_motion_set_4_13():
    box = IntegratorChainTimingLaw(3).state_bounds(-5.3, 0.0)
    np.testing.assert_array_equal(box.lower, [-5.3, 0.0, -np.inf])
    np.testing.assert_array_equal(box.upper, [0.0, np.inf, np.inf])
    box = FirstOrderTimingLaw().state_bounds(-30.0)
    np.testing.assert_array_equal(box.lower, [-30.0])
    np.testing.assert_array_equal(box.upper, [0.0])
    with pytest.raises(ValueError, match="inverted"):
        IntegratorChainTimingLaw(2).state_bounds(1.0, 0.0)


def test_discretize_is_exact_for_the_chain():
    law = IntegratorChainTimingLaw(2)
    Ad, Bd = law.discretize(0.5)
    np.testing.assert_allclose(Ad, [[1.0, 0.5], [0.0, 1.0]], atol=1e-14)
    np.testing.assert_allclose(Bd, [[0.125], [0.5]], atol=1e-14)
    with pytest.raises(ValueError, match="positive"):
        law.discretize(0.0)


def test_assumption_5_2_holds_for_positive_lambda_and_fails_for_the_printed_sign():
    # Erratum: the thesis prints λ = -1e-3 below (5.14); with v_E = 0 only λ > 0 moves forward.
    good = FirstOrderTimingLaw(lam=1e-3)
    assert good.satisfies_assumption_5_2(theta0=-30.0, v_lower=0.0)
    good.check_forward_motion(-30.0, 0.0)
    bad = FirstOrderTimingLaw(lam=-1e-3)
    assert not bad.satisfies_assumption_5_2(theta0=-30.0, v_lower=0.0)
    with pytest.raises(ValueError, match=r"Assumption 5.2.*θ = -30"):
        bad.check_forward_motion(-30.0, 0.0)
    # With a positive lower input bound, g = 1e-3 θ + 0.01 is positive for θ > -10.
    assert bad.satisfies_assumption_5_2(theta0=-5.0, v_lower=0.01)
    # g(θ1) < 0 inside: λ = 1, v = -0.5 on [-1, 0): g = -θ - 0.5 crosses zero at θ = -0.5.
    with pytest.raises(ValueError, match=r"θ = -0.5"):
        FirstOrderTimingLaw(lam=1.0).check_forward_motion(-1.0, -0.5)
    with pytest.raises(ValueError, match="theta0 < theta1"):
        good.check_forward_motion(0.0, 0.0)


def simulate_law(law, z0, v, t_final):
    builder = DiagramBuilder()
    system = builder.AddNamedSystem("timing_law", TimingLawSystem(law))
    source = builder.AddNamedSystem("v_source", ConstantVectorSource([v]))
    builder.Connect(source.get_output_port(), system.get_v_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    system.set_path_state(context, z0)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    simulator.AdvanceTo(t_final)
    z_context = system.GetMyContextFromRoot(context)
    z_out = system.get_z_output_port().Eval(z_context)
    np.testing.assert_array_equal(z_out, system.get_path_state(context))
    return z_out


@pytest.mark.parametrize("lam", [1e-3, 0.5])
def test_first_order_system_matches_closed_form(lam):
    theta0, v, t = -30.0, 2.0, 4.0
    z = simulate_law(FirstOrderTimingLaw(lam), [theta0], v, t)
    expected = v / lam + (theta0 - v / lam) * np.exp(-lam * t)
    np.testing.assert_allclose(z, [expected], rtol=1e-8, atol=1e-8)


def test_chain_of_order_two_matches_polynomial():
    theta0, dtheta0, v, t = -5.3, 0.2, -0.4, 3.0
    z = simulate_law(IntegratorChainTimingLaw(2), [theta0, dtheta0], v, t)
    expected = [theta0 + dtheta0 * t + 0.5 * v * t**2, dtheta0 + v * t]
    np.testing.assert_allclose(z, expected, rtol=1e-9, atol=1e-9)


def test_system_ports_and_default_state():
    system = TimingLawSystem(IntegratorChainTimingLaw(3), z0=[-1.0, 0.0, 0.0])
    assert system.num_input_ports() == 1 and system.num_output_ports() == 1
    assert system.get_v_input_port().get_name() == "v"
    assert system.get_z_output_port().get_name() == "z"
    assert system.get_v_input_port().size() == 1
    assert system.get_z_output_port().size() == 3
    context = system.CreateDefaultContext()
    np.testing.assert_array_equal(system.get_z_output_port().Eval(context), [-1.0, 0.0, 0.0])
    system.get_v_input_port().FixValue(context, [2.0])
    derivatives = system.AllocateTimeDerivatives()
    system.CalcTimeDerivatives(context, derivatives)
    np.testing.assert_array_equal(derivatives.CopyToVector(), [0.0, 0.0, 2.0])
    system.get_v_input_port().FixValue(context, [np.nan])
    with pytest.raises(ValueError, match="non-finite"):
        system.CalcTimeDerivatives(context, derivatives)


@pytest.mark.parametrize("order", [0, -1])
def test_chain_order_below_one_refused(order):
    with pytest.raises(ValueError, match="order must be >= 1"):
        IntegratorChainTimingLaw(order)


@pytest.mark.parametrize("order", [2.0, "2", True])
def test_chain_order_must_be_an_integer(order):
    with pytest.raises(TypeError):
        IntegratorChainTimingLaw(order)


def test_bad_sizes_and_nan_refused():
    law = IntegratorChainTimingLaw(2)
    with pytest.raises(ValueError, match="last axis"):
        law.f(np.zeros(3), [0.0])
    with pytest.raises(ValueError, match="last axis"):
        law.f(np.zeros(2), [0.0, 1.0])
    with pytest.raises(ValueError, match="last axis"):
        law.jacobians(np.zeros((4, 1)), np.zeros((4, 1)))
    with pytest.raises(ValueError, match="2 entries"):
        TimingLawSystem(law, z0=[0.0])
    with pytest.raises(ValueError, match="finite"):
        TimingLawSystem(law, z0=[0.0, np.nan])
    system = TimingLawSystem(law)
    context = system.CreateDefaultContext()
    with pytest.raises(ValueError, match="2 entries"):
        system.set_path_state(context, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite"):
        system.set_path_state(context, [np.inf, 0.0])
    with pytest.raises(ValueError, match="finite"):
        FirstOrderTimingLaw(lam=np.nan)
    with pytest.raises(TypeError):
        FirstOrderTimingLaw(lam="fast")
    with pytest.raises(ValueError, match="finite"):
        FirstOrderTimingLaw().check_forward_motion(np.nan, 0.0)
    with pytest.raises(TypeError, match="TimingLaw"):
        TimingLawSystem(object())
    with pytest.raises(ValueError, match="square"):
        LinearTimingLaw(np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="rows"):
        LinearTimingLaw(np.zeros((2, 2)), np.zeros(3))
