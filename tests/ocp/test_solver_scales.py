"""The solver's default scales: from the finite bounds (and the path's domain), 1 with one
warning naming the variables that have neither a bound nor a scale."""

import warnings

import numpy as np
import pytest

from drake_mpfc.bounds import Box
from drake_mpfc.ocp.discretisation import solver_scales
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.cstr import CstrModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel
from drake_mpfc.problems import (
    MPFCProblem,
    SetPointProblem,
    TrackingProblem,
    mpfc_ocp,
    set_point_ocp,
    tracking_ocp,
)
from drake_mpfc.thesis.car import car_path
from drake_mpfc.thesis.robot import robot_path
from drake_mpfc.timing import FirstOrderTimingLaw, IntegratorChainTimingLaw

CSTR = CstrModel()
T_S, TC_S = CSTR.steady_state(0.6)
X_S, U_S = np.array([0.6, float(T_S)]), np.array([float(TC_S)])


def no_warning(build):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return build()


def one_warning(build):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = build()
    assert len(caught) == 1 and caught[0].category is UserWarning
    return result, str(caught[0].message)


def test_box_magnitude_is_the_largest_finite_bound():
    box = Box([-2.0, 0.0, -np.inf, -np.inf, 300.0], [1.0, np.inf, 5.0, np.inf, 400.0])
    np.testing.assert_array_equal(box.magnitude(), [2.0, 0.0, 5.0, 0.0, 400.0])


def test_solver_scales_keep_what_is_given_and_name_what_is_missing():
    states = Box([-2.0, 0.0, -np.inf], [2.0, np.inf, np.inf])
    inputs = Box([-3.0], [3.0])
    (s, u), message = one_warning(lambda: solver_scales(None, None, states, inputs,
                                                        ("a", "b", "c"), ("w",)))
    np.testing.assert_array_equal(s, [2.0, 1.0, 1.0])
    np.testing.assert_array_equal(u, [3.0])
    assert message == ("no nonzero finite bound and no scale for the states ('b', 'c'): "
                       "scale 1 used; give state_scale to the problem")
    s, u = no_warning(lambda: solver_scales([1.0, 2.0, 3.0], None, states, inputs,
                                            ("a", "b", "c"), ("w",)))
    np.testing.assert_array_equal(s, [1.0, 2.0, 3.0])
    _, message = one_warning(lambda: solver_scales(None, None, states, Box.unbounded(1),
                                                   ("a", "b", "c"), ("w",)))
    assert message == ("no nonzero finite bound and no scale for the states ('b', 'c') and "
                       "the inputs ('w'): scale 1 used; give state_scale and input_scale to "
                       "the problem")


def test_set_point_scales_from_the_plant_bounds():
    pb = SetPointProblem(CSTR, X_S, U_S, Q=np.eye(2), R=np.eye(1), horizon=1.0)
    ocp = no_warning(lambda: set_point_ocp(pb))
    np.testing.assert_array_equal(ocp.state_scale, [0.9, 400.0])  # c_A <= 0.9, T <= 400
    np.testing.assert_array_equal(ocp.input_scale, [350.0])       # T_C <= 350
    assert pb.state_scale is None  # the description stays as given


class Steady:
    def state(self, t):
        return np.broadcast_to(X_S, np.shape(t) + (2,))

    def input(self, t):
        return np.broadcast_to(U_S, np.shape(t) + (1,))


def test_tracking_scales_from_the_plant_bounds_or_as_given():
    pb = TrackingProblem(model=CSTR, reference=Steady(), Q=np.eye(2), R=np.eye(1),
                         horizon=1.0, input_scale=[10.0])
    ocp = no_warning(lambda: tracking_ocp(pb))
    np.testing.assert_array_equal(ocp.state_scale, [0.9, 400.0])
    np.testing.assert_array_equal(ocp.input_scale, [10.0])


def robot_problem(**kw):
    model = TwoLinkArmModel()
    return MPFCProblem(plant=model, path=robot_path(), timing=IntegratorChainTimingLaw(2),
                       Q=np.diag([1e5, 1e5, 10.0, 10.0, 5.0]), R=np.diag([1e-6, 1e-6, 1e-4]),
                       horizon=0.75, error_derivative=True, v_bounds=(-50.0, 50.0),
                       periodic_states=(0, 1), **kw)


@pytest.mark.parametrize("hard", [False, True])
def test_mpfc_scales_from_bounds_and_the_path_domain(hard):
    pb = robot_problem(hard_path_state_bounds=hard)
    ocp, _ = no_warning(lambda: mpfc_ocp(pb))
    w, t = pb.plant.params.joint_speed_limit, pb.plant.params.torque_limit
    # q by the path's extent (y = q selects them), q' by its bound, θ by the domain
    # [-5.3, 0], θ' >= 0 gives nothing: one path length per horizon, 5.3 / 0.75
    q = robot_path()(np.linspace(-5.3, 0.0, 201))
    np.testing.assert_allclose(ocp.state_scale, [np.abs(q[:, 0]).max(), np.abs(q[:, 1]).max(),
                                                 w, w, 5.3, 5.3 / 0.75])
    assert abs(ocp.state_scale[0] - (5.3 + np.pi / 3)) < 1e-9
    np.testing.assert_allclose(ocp.input_scale, [t, t, 50.0])


def test_mpfc_warns_about_a_state_neither_bounded_nor_given_by_the_path():
    """A free angle that the output does not select and that is not declared periodic."""
    from pydrake.symbolic import Variable, cos, sin

    from drake_mpfc.paths import SplinePath
    from drake_mpfc.plants.symbolic import SymbolicPlantModel

    px, py, psi, s, r = (Variable(n) for n in ("px", "py", "psi", "s", "r"))
    model = SymbolicPlantModel([px, py, psi], [s, r], [s * cos(psi), s * sin(psi), r],
                               [px, py], input_bounds=([0.0, -1.0], [1.0, 1.0]))
    path = SplinePath([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0]])

    def problem(**kw):
        return MPFCProblem(plant=model, path=path, timing=IntegratorChainTimingLaw(2),
                           Q=np.eye(3), R=np.eye(3), horizon=1.0, **kw)

    (ocp, _), message = one_warning(lambda: mpfc_ocp(problem()))
    assert message == ("no nonzero finite bound and no scale for the states ('psi'): "
                       "scale 1 used; give state_scale to the problem")
    ocp, _ = no_warning(lambda: mpfc_ocp(problem(periodic_states=(2,))))
    assert ocp.state_scale[2] == pytest.approx(np.pi)
    assert ocp.state_scale[0] == pytest.approx(2.0)  # the path's extent in px


def test_mpfc_takes_the_magnitudes_of_a_state_space_path_where_the_states_are_free():
    def car(**kw):
        return MPFCProblem(plant=CarModel(), path=car_path(), timing=FirstOrderTimingLaw(1e-3),
                           Q=np.diag([8e4, 8e5, 8e4, 0.5]), R=np.diag([10.0, 10.0, 1.0]),
                           horizon=1.0, **kw)

    ocp, _ = no_warning(lambda: mpfc_ocp(car(v_bounds=(0.0, 6.0))))
    extent = np.abs(car_path()(np.linspace(-30.0, 0.0, 201))).max(axis=0)
    np.testing.assert_allclose(ocp.state_scale, np.r_[extent, 30.0])  # θ in [-30, 0]
    np.testing.assert_allclose(ocp.input_scale, [CarModel().input_bounds.upper[0],
                                                 CarModel().input_bounds.upper[1], 6.0])
    # v >= 0 alone gives no magnitude: one path length per horizon (T_p = 1)
    ocp, _ = no_warning(lambda: mpfc_ocp(car(v_bounds=(0.0, np.inf))))
    assert ocp.input_scale[2] == pytest.approx(30.0)
    ocp, _ = no_warning(lambda: mpfc_ocp(car(v_bounds=(0.0, np.inf), state_scale=np.ones(4),
                                             input_scale=np.ones(3))))
    np.testing.assert_array_equal(ocp.state_scale, np.ones(4))
