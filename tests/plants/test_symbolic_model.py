"""Each thesis plant written once symbolically (`SymbolicPlantModel`) equals its
hand-written model: f, Jacobians, output and the output MPFC's derivatives; bad input is
refused with a message naming the problem; the model's Drake system integrates f."""

import numpy as np
import pytest
from pydrake.symbolic import Variable, cos, sin
from pydrake.systems.framework import LeafSystem

from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.cstr import CstrModel
from drake_mpfc.plants.ship import ShipModel
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel
from drake_mpfc.plants.van_de_vusse import VanDeVusseModel
from drake_mpfc.thesis.car import car_symbolic_model
from drake_mpfc.thesis.cstr import cstr_symbolic_model
from drake_mpfc.thesis.robot import PLANT_PARAMS, two_link_arm_symbolic_model, two_link_arm_system
from drake_mpfc.thesis.ship import ship_symbolic_model
from drake_mpfc.thesis.van_de_vusse import van_de_vusse_symbolic_model


def _uniform(rng, lead, lower, upper):
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    return lower + (upper - lower) * rng.uniform(size=lead + lower.shape)


# (hand-written model, symbolic model, sampler of (x, u) in the plant's operating range)
PLANTS = {
    "car": (CarModel(), car_symbolic_model,
            lambda rng, lead: (_uniform(rng, lead, [-30, -5, -3], [0, 5, 3]),
                               _uniform(rng, lead, [0, -0.63], [6, 0.63]))),
    "cstr": (CstrModel(), cstr_symbolic_model,
             lambda rng, lead: (_uniform(rng, lead, [0.1, 300], [0.9, 400]),
                                _uniform(rng, lead, [270], [350]))),
    "ship": (ShipModel(), ship_symbolic_model,
             lambda rng, lead: (_uniform(rng, lead, [-1e3, -1e3, -3, -0.05], [1e3, 1e3, 3, 0.05]),
                                _uniform(rng, lead, [-0.85], [0.85]))),
    "robot": (TwoLinkArmModel(PLANT_PARAMS), two_link_arm_symbolic_model,
              lambda rng, lead: (_uniform(rng, lead, [-7, -7, -4.7, -4.7], [7, 7, 4.7, 4.7]),
                                 _uniform(rng, lead, [-4e3, -4e3], [4e3, 4e3]))),
    "van_de_vusse": (VanDeVusseModel(), van_de_vusse_symbolic_model,
                     lambda rng, lead: (_uniform(rng, lead, [2, 0.5, 100], [4, 1.5, 115]),
                                        _uniform(rng, lead, [0, 106.2], [40, 115]))),
}
LEADS = [(2, 7), ()]


@pytest.fixture(scope="module", params=sorted(PLANTS))
def plant(request):
    hand, make, sample = PLANTS[request.param]
    return hand, make(hand), sample


def assert_close(actual, desired, rtol):
    """Entrywise relative to rtol, with an absolute floor of rtol times the largest entry
    (entries that cancel to ~0 carry the rounding of their terms)."""
    actual, desired = np.asarray(actual), np.asarray(desired)
    assert actual.shape == desired.shape
    scale = np.max(np.abs(desired), initial=0.0)
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=rtol * scale)


def test_sizes_bounds_and_names_are_the_hand_written_ones(plant):
    hand, sym, _ = plant
    assert isinstance(sym, SymbolicPlantModel)
    assert (sym.nx, sym.nu, sym.ny) == (hand.nx, hand.nu, hand.ny)
    assert sym.state_names == hand.state_names and sym.input_names == hand.input_names
    for a, b in ((sym.state_bounds, hand.state_bounds), (sym.input_bounds, hand.input_bounds)):
        np.testing.assert_array_equal(a.lower, b.lower)
        np.testing.assert_array_equal(a.upper, b.upper)


@pytest.mark.parametrize("lead", LEADS)
def test_f_jacobians_and_output_equal_the_hand_written_model(plant, lead):
    hand, sym, sample = plant
    x, u = sample(np.random.default_rng(1), lead)
    f, A, B = sym.linearize(x, u)
    assert f.shape == lead + (hand.nx,) and A.shape == lead + (hand.nx, hand.nx)
    assert B.shape == lead + (hand.nx, hand.nu)
    for got, want in zip((f, A, B), hand.linearize(x, u)):
        assert_close(got, want, 1e-12)
    assert_close(sym.f(x, u), hand.f(x, u), 1e-12)
    for got, want in zip(sym.jacobians(x, u), hand.jacobians(x, u)):
        assert_close(got, want, 1e-12)
    assert_close(sym.h(x), hand.h(x), 1e-12)
    assert_close(sym.output_jacobian(x), hand.output_jacobian(x), 1e-12)


@pytest.mark.parametrize("lead", LEADS)
def test_output_rate_and_curvatures_equal_the_finite_difference_defaults(plant, lead):
    """The generated exact second-order terms against the base class's central
    differences of the hand-written exact Jacobians (hence the looser tolerances)."""
    hand, sym, sample = plant
    rng = np.random.default_rng(2)
    x, u = sample(rng, lead)
    for got, want in zip(sym.output_rate(x, u), hand.output_rate(x, u)):
        assert_close(got, want, 1e-7)
    lam = rng.normal(size=lead + (hand.ny,))
    assert_close(sym.output_curvature(x, lam), hand.output_curvature(x, lam), 1e-6)
    mu = rng.normal(size=lead + (hand.ny,))
    H = sym.output_rate_curvature(x, u, mu)
    assert H.shape == lead + (hand.nx + hand.nu,) * 2
    np.testing.assert_allclose(H, np.swapaxes(H, -1, -2), rtol=1e-12,
                               atol=1e-12 * np.max(np.abs(H), initial=1.0))
    assert_close(H, hand.output_rate_curvature(x, u, mu), 1e-5)


def test_constant_output_jacobian(plant):
    hand, sym, _ = plant
    C = hand.constant_output_jacobian()
    if C is None:  # Van de Vusse: the flat output (4.63) is nonlinear
        assert sym.constant_output_jacobian() is None
    else:
        np.testing.assert_array_equal(sym.constant_output_jacobian(), C)


def test_system_is_a_leaf_system_whose_derivatives_are_f(plant):
    hand, sym, sample = plant
    x0, u = sample(np.random.default_rng(3), ())
    system = sym.system(x0)
    assert isinstance(system, LeafSystem) and system.model is sym
    context = system.CreateDefaultContext()
    system.get_control_input_port().FixValue(context, u)
    np.testing.assert_array_equal(system.get_state_output_port().Eval(context), x0)
    assert_close(system.get_output_port_y().Eval(context), hand.h(x0), 1e-12)
    assert_close(system.EvalTimeDerivatives(context).CopyToVector(), hand.f(x0, u), 1e-12)


# ---------------------------------------------------------------- a nonlinear output


class ToolTipArm(TwoLinkArmModel):
    """The hand-written arm with the tool position (5.21g) as its output; its output rate
    and curvatures are the base class's (finite differences of ∂h/∂x)."""

    def h(self, x):
        return self.tool_position(np.asarray(x)[..., :2])

    def output_jacobian(self, x):
        p, x = self.params, np.asarray(x, dtype=float)
        q1, q12 = x[..., 0], x[..., 0] + x[..., 1]
        J = np.zeros(x.shape[:-1] + (2, 4))  # ∂y/∂q; zero in q'
        J[..., 0, 0] = -p.a1 * np.sin(q1) - p.a2 * np.sin(q12)
        J[..., 0, 1] = -p.a2 * np.sin(q12)
        J[..., 1, 0] = p.a1 * np.cos(q1) + p.a2 * np.cos(q12)
        J[..., 1, 1] = p.a2 * np.cos(q12)
        return J


def tool_tip_model():
    """The arm with h = (a1 cos q1 + a2 cos(q1 + q2), a1 sin q1 + a2 sin(q1 + q2)), by hand
    and symbolically."""
    arm = ToolTipArm(PLANT_PARAMS)
    p = arm.params

    def h(x):
        q1, q2 = x[0], x[1]
        return [p.a1 * cos(q1) + p.a2 * cos(q1 + q2), p.a1 * sin(q1) + p.a2 * sin(q1 + q2)]

    return arm, two_link_arm_symbolic_model(arm, h=h)


def test_a_nonlinear_output_has_the_rate_of_its_jacobian():
    arm, tip = tool_tip_model()
    rng = np.random.default_rng(4)
    x, u = PLANTS["robot"][2](rng, (2, 7))
    assert_close(tip.h(x), arm.h(x), 1e-12)
    J = arm.output_jacobian(x)
    assert_close(tip.output_jacobian(x), J, 1e-12)
    y_dot, y_x, y_u = tip.output_rate(x, u)
    # y' = J(q) q', a function of q and q' only
    assert_close(y_dot, np.einsum("...ij,...j->...i", J[..., :2], x[..., 2:]), 1e-12)
    assert_close(y_x[..., 2:], J[..., :2], 1e-12)
    np.testing.assert_array_equal(y_u, 0.0)
    for got, want in zip((y_dot, y_x, y_u), arm.output_rate(x, u)):
        assert_close(got, want, 1e-7)
    assert tip.constant_output_jacobian() is None
    assert arm.constant_output_jacobian() is None
    lam = rng.normal(size=(2, 7, 2))
    assert_close(tip.output_curvature(x, lam), arm.output_curvature(x, lam), 1e-6)
    assert_close(tip.output_rate_curvature(x, u, lam), arm.output_rate_curvature(x, u, lam),
                 1e-5)


def test_a_linear_output_gives_its_matrix():
    model = two_link_arm_symbolic_model(h=lambda x: [x[0] + 2.0 * x[1] - 1.0, 3.0 * x[3]])
    np.testing.assert_array_equal(model.constant_output_jacobian(),
                                  [[1.0, 2.0, 0.0, 0.0], [0.0, 0.0, 0.0, 3.0]])


# ---------------------------------------------------------------- bad input


def variables(*names):
    return [Variable(n) for n in names]


def test_bad_expressions_are_refused_with_what_is_wrong():
    x1, x2, u1, w = variables("x1", "x2", "u1", "w")
    f = [x2, -x1 + u1]
    with pytest.raises(ValueError, match=r"f\[1\] = .* depends on \['w'\]"):
        SymbolicPlantModel([x1, x2], [u1], [x2, u1 * w])
    with pytest.raises(ValueError, match=r"h\[0\] = .* depends on \['u1'\]"):
        SymbolicPlantModel([x1, x2], [u1], f, h=[x1 + u1])
    with pytest.raises(ValueError, match=r"h\[0\] = .* depends on \['w'\]"):
        SymbolicPlantModel([x1, x2], [u1], f, h=[w * x1])
    with pytest.raises(ValueError, match=r"x and u share variables: \['x2'\]"):
        SymbolicPlantModel([x1, x2], [x2], f)
    with pytest.raises(ValueError, match="f has 1 entries for 2 states"):
        SymbolicPlantModel([x1, x2], [u1], [x2])
    with pytest.raises(ValueError, match="f has 3 entries for 2 states"):
        SymbolicPlantModel([x1, x2], [u1], f + [x1])
    with pytest.raises(ValueError, match="x has repeated variables"):
        SymbolicPlantModel([x1, x1], [u1], f)


def test_bad_bounds_and_names_are_refused_with_what_is_wrong():
    x1, x2, u1 = variables("x1", "x2", "u1")
    args = ([x1, x2], [u1], [x2, -x1 + u1])
    with pytest.raises(ValueError, match="state_bounds: lower must have 2 entries, got 3"):
        SymbolicPlantModel(*args, state_bounds=([0, 0, 0], [1, 1]))
    with pytest.raises(ValueError, match="input_bounds: upper must have 1 entries, got 2"):
        SymbolicPlantModel(*args, input_bounds=(-1.0, [1.0, 2.0]))
    with pytest.raises(ValueError, match=r"state_bounds\[x2\] = \[inf, inf\] admits no value"):
        SymbolicPlantModel(*args, state_bounds=([0.0, np.inf], np.inf))
    with pytest.raises(ValueError, match=r"input_bounds\[u1\] = \[-inf, -inf\] admits no"):
        SymbolicPlantModel(*args, input_bounds=(-np.inf, -np.inf))
    with pytest.raises(ValueError, match=r"state_bounds\[x1\] = \[nan, 1.0\] admits no value"):
        SymbolicPlantModel(*args, state_bounds=([np.nan, 0.0], 1.0))
    with pytest.raises(ValueError, match=r"input_bounds\[u1\] = \[1.0, -1.0\] admits no value"):
        SymbolicPlantModel(*args, input_bounds=(1.0, -1.0))
    with pytest.raises(TypeError, match="state_bounds must be a Box or a"):
        SymbolicPlantModel(*args, state_bounds=1.0)
    with pytest.raises(ValueError, match="state_names must have 2 entries, got 3"):
        SymbolicPlantModel(*args, state_names=("a", "b", "c"))
    with pytest.raises(ValueError, match="input_names must have 1 entries, got 0"):
        SymbolicPlantModel(*args, input_names=())
    model = SymbolicPlantModel(*args, state_bounds=([0.0, -np.inf], [1.0, np.inf]),
                               input_bounds=(-2.0, 2.0), state_names=("p", "v"), name="cart")
    assert model.state_names == ("p", "v") and model.input_names == ("u1",)
    np.testing.assert_array_equal(model.input_bounds.lower, [-2.0])
    assert "cart" in repr(model)


def test_a_hand_written_model_of_other_sizes_is_refused():
    with pytest.raises(ValueError, match="CarModel has nx = 3, nu = 2"):
        two_link_arm_system().plant_model(CarModel())
