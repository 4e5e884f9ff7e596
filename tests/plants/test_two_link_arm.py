"""The robot (5.21) of Section 5.2.2: prediction model against its URDF MultibodyPlant."""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex
from pydrake.systems.framework import DiagramBuilder

from drake_mpfc.plants.two_link_arm import (
    TWO_LINK_ARM_URL,
    AddTwoLinkArm,
    ConfigureParser,
    TwoLinkArmModel,
    TwoLinkArmParams,
    two_link_arm_urdf_path,
    wrap_to_branch,
)
from drake_mpfc.testing import (
    check_model_jacobians,
    check_vectorised,
    random_points,
    simulate_against_solve_ivp,
)

# The URDF's gravity coefficient g2 = m2 l2 g = 25 * 9.81 = 245.25; Table 5.1 rounds it
# to 245.3. Comparisons of the dynamics to round-off use the exact value.
EXACT = TwoLinkArmModel(TwoLinkArmParams(g2=25 * 9.81))
MODEL = TwoLinkArmModel()


def _plant() -> MultibodyPlant:
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(two_link_arm_urdf_path()))
    plant.Finalize()
    return plant


def _random_states(seed, n):
    """q in [-2 pi, 2 pi]^2, q' and u inside the bounds (5.22)."""
    w = MODEL.params.joint_speed_limit
    box = ([-2 * np.pi, -2 * np.pi, -w, -w], [2 * np.pi, 2 * np.pi, w, w])
    return random_points(MODEL, n, seed, state_box=box)


def test_urdf_alone_gives_the_welded_two_dof_arm():
    plant = _plant()
    assert plant.num_positions() == 2
    assert plant.num_velocities() == 2
    assert plant.num_actuators() == 2
    assert plant.num_actuated_dofs() == 2
    assert len(plant.GetFloatingBaseBodies()) == 0
    base_weld = plant.GetJointByName("base_weld")
    assert base_weld.type_name() == "weld"
    assert base_weld.parent_body().index() == plant.world_body().index()
    for name, start in (("shoulder", 0), ("elbow", 1)):
        joint = plant.GetJointByName(name)
        assert joint.type_name() == "revolute"
        assert joint.position_start() == start
        assert np.all(np.isinf(joint.position_lower_limits()))  # continuous joint
        assert np.all(np.isinf(joint.position_upper_limits()))
    reflected = [plant.get_joint_actuator(JointActuatorIndex(i)).default_reflected_inertia()
                 for i in range(2)]
    np.testing.assert_allclose(reflected, [100.0, 99.0], rtol=1e-12)


def test_package_url_resolves_through_configure_parser():
    plant = MultibodyPlant(0.0)
    parser = ConfigureParser(Parser(plant))
    ConfigureParser(parser)  # idempotent
    (instance,) = parser.AddModelsFromUrl(TWO_LINK_ARM_URL)
    plant.Finalize()
    assert plant.num_positions(instance) == 2
    assert plant.HasFrameNamed("tool", instance)


def test_mass_matrix_bias_and_gravity_match_the_plant():
    plant = _plant()
    context = plant.CreateDefaultContext()
    x, _ = _random_states(0, 200)
    M = MODEL.mass_matrix(x[:, :2])
    C = MODEL.coriolis(x[:, :2], x[:, 2:])
    g = MODEL.gravity(x[:, :2])
    for k in range(x.shape[0]):
        plant.SetPositionsAndVelocities(context, x[k])
        np.testing.assert_allclose(plant.CalcMassMatrix(context), M[k], rtol=0, atol=1e-9)
        # MultibodyPlant's bias term is C(q, q') q' with the corrected (5.21e).
        np.testing.assert_allclose(plant.CalcBiasTerm(context), C[k] @ x[k, 2:],
                                   rtol=0, atol=1e-9)
        # tau_g = -g(q); 0.05 N m is the rounding of g2 in Table 5.1.
        np.testing.assert_allclose(plant.CalcGravityGeneralizedForces(context), -g[k],
                                   rtol=0, atol=0.1)


def test_coriolis_matrix_is_consistent_with_the_mass_matrix():
    # B'(q) - 2 C(q, q') is skew-symmetric for the corrected (5.21e).
    x, _ = _random_states(1, 50)
    p = MODEL.params
    s2, q2d = np.sin(x[:, 1]), x[:, 3]
    dB = np.zeros((50, 2, 2))
    dB[:, 0, 0] = -p.b2 * s2 * q2d
    dB[:, 0, 1] = dB[:, 1, 0] = -p.b4 * s2 * q2d
    N = dB - 2 * MODEL.coriolis(x[:, :2], x[:, 2:])
    np.testing.assert_allclose(N, -np.swapaxes(N, -1, -2), atol=1e-12)


def test_f_matches_the_plant_forward_dynamics():
    plant = _plant()
    context = plant.CreateDefaultContext()
    x, u = _random_states(2, 50)
    xdot = EXACT.f(x, u)
    for k in range(x.shape[0]):
        plant.SetPositionsAndVelocities(context, x[k])
        plant.get_actuation_input_port().FixValue(context, u[k])
        derivatives = plant.EvalTimeDerivatives(context).CopyToVector()
        np.testing.assert_allclose(xdot[k], derivatives, rtol=0, atol=1e-9)
        M = plant.CalcMassMatrix(context)
        rhs = u[k] - plant.CalcBiasTerm(context) + plant.CalcGravityGeneralizedForces(context)
        np.testing.assert_allclose(xdot[k, 2:], np.linalg.solve(M, rhs), rtol=0, atol=1e-9)
    # Table 5.1's rounded g2 (docs/thesis_examples.md, D3) changes the accelerations by
    # less than 1e-3 rad/s^2.
    assert np.max(np.abs(MODEL.f(x, u) - xdot)) < 1e-3


def test_jacobians_match_central_differences():
    x, u = _random_states(3, 20)
    # rtol 1e-8 of each Jacobian's largest entry (below 14 for A, 0.009 for B): within the
    # former atol 1e-5 (A) and 1e-9 (B).
    check_model_jacobians(MODEL, x, u, rtol=1e-8)
    C = MODEL.output_jacobian(x)
    np.testing.assert_array_equal(C, np.broadcast_to(np.eye(2, 4), (20, 2, 4)))
    np.testing.assert_array_equal(MODEL.h(x), x[:, :2])


def test_vectorised_over_leading_axes():
    x, u = _random_states(4, 6)
    X, U = x.reshape(2, 3, 4), u.reshape(2, 3, 2)
    check_vectorised(MODEL, X, U)
    np.testing.assert_array_equal(MODEL.f(X, U).reshape(6, 4), MODEL.f(x, u))
    assert MODEL.tool_position(X[..., :2]).shape == (2, 3, 2)
    np.testing.assert_allclose(
        MODEL.inverse_dynamics(x[:, :2], x[:, 2:], MODEL.f(x, u)[:, 2:]), u, atol=1e-9)
    with pytest.raises(ValueError, match="shape"):
        MODEL.f(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        MODEL.jacobians(np.zeros(4), np.zeros(3))


def test_tool_position_matches_the_tool_frame():
    plant = _plant()
    context = plant.CreateDefaultContext()
    tool = plant.GetFrameByName("tool")
    q = np.random.default_rng(5).uniform(-7, 7, (50, 2))
    y = MODEL.tool_position(q)
    for k in range(q.shape[0]):
        plant.SetPositions(context, q[k])
        p_WT = tool.CalcPoseInWorld(context).translation()
        np.testing.assert_allclose(p_WT, [y[k, 0], 0.0, y[k, 1]], rtol=0, atol=1e-12)
    # q = 0: the arm stretched horizontally along +x.
    np.testing.assert_allclose(MODEL.tool_position([0.0, 0.0]), [2.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(MODEL.tool_position([np.pi / 2, 0.0]), [0.0, 2.0], atol=1e-15)


def test_wrap_to_branch_moves_the_initial_condition_to_the_path():
    # x(0) = (-5.86, 2.43, 0, 0), theta0 = -5.3 and the path (5.23)
    # p(theta) = (theta - pi/3, 5 cos(0.6 (theta - pi/3))).
    theta0 = -5.3
    p0 = np.array([theta0 - np.pi / 3, 5 * np.cos(0.6 * (theta0 - np.pi / 3))])
    np.testing.assert_allclose(p0[1], -3.929, atol=5e-4)
    q = wrap_to_branch([-5.86, 2.43], p0)
    np.testing.assert_allclose(q, [-5.86, 2.43 - 2 * np.pi], atol=1e-14)
    np.testing.assert_allclose(q[1], -3.853, atol=5e-4)
    assert abs(q[1] - p0[1]) == pytest.approx(0.076, abs=5e-4)
    # Vectorised, and the identity on the nearest branch.
    qs = np.array([[0.1, 7.0], [-13.0, 3.0]])
    w = wrap_to_branch(qs, 0.0)
    assert np.all(np.abs(w) <= np.pi)
    np.testing.assert_allclose(np.round((w - qs) / (2 * np.pi)), (w - qs) / (2 * np.pi),
                               atol=1e-12)
    np.testing.assert_array_equal(wrap_to_branch(p0, p0), p0)
    with pytest.raises(ValueError):
        wrap_to_branch([np.nan, 0.0], 0.0)


def test_bounds():
    w = 1.5 * np.pi
    np.testing.assert_array_equal(MODEL.state_bounds.lower, [-np.inf, -np.inf, -w, -w])
    np.testing.assert_array_equal(MODEL.state_bounds.upper, [np.inf, np.inf, w, w])
    np.testing.assert_array_equal(MODEL.input_bounds.lower, [-4000.0, -4000.0])
    np.testing.assert_array_equal(MODEL.input_bounds.upper, [4000.0, 4000.0])
    assert MODEL.state_bounds.violation([100.0, -100.0, w, -w]) == 0.0
    assert MODEL.input_bounds.violation([4001.0, 0.0]) == pytest.approx(1.0)


def test_offset_input_is_gravity_at_the_path_end():
    # u~ = g(p(0)) with p(0) = (-pi/3, 5 cos(-0.2 pi)) (the text's (263.0, -262.5) is wrong).
    p_end = np.array([-np.pi / 3, 5 * np.cos(0.6 * (-np.pi / 3))])
    np.testing.assert_allclose(MODEL.gravity(p_end), [149.6, -242.8], atol=0.05)


def test_params_validation():
    assert TwoLinkArmParams().joint_speed_limit == pytest.approx(1.5 * np.pi)
    with pytest.raises(ValueError, match="positive definite"):
        TwoLinkArmParams(b4=200.0)
    with pytest.raises(ValueError, match="b5"):
        TwoLinkArmParams(b5=-1.0)
    with pytest.raises(ValueError, match="torque_limit"):
        TwoLinkArmParams(torque_limit=0.0)
    with pytest.raises(ValueError, match="finite"):
        TwoLinkArmParams(g1=math.inf)
    with pytest.raises(TypeError):
        TwoLinkArmParams(c1="-25")
    with pytest.raises(TypeError):
        TwoLinkArmModel(params={"b1": 200.0})
    with pytest.raises(ValueError):
        AddTwoLinkArm(DiagramBuilder(), time_step=-1e-3)


def test_continuous_plant_simulation_matches_the_model():
    def add_plant(builder):
        arm = AddTwoLinkArm(builder, time_step=0.0)
        assert arm.plant.time_step() == 0.0 and arm.visualizer is None
        return arm.plant

    x0 = np.array([-5.86, 2.43 - 2 * np.pi, 0.5, -0.3])
    run = simulate_against_solve_ivp(add_plant, EXACT, x0, [900.0, -150.0], 0.5,
                                     input_port="actuation", rtol=0.0, atol=1e-6)
    assert np.max(np.abs(run.x - x0)) > 0.1  # it moved


def test_add_two_link_arm_with_headless_meshcat():
    meshcat = Meshcat()
    builder = DiagramBuilder()
    arm = AddTwoLinkArm(builder, time_step=1e-3, meshcat=meshcat)
    assert arm.plant.time_step() == 1e-3 and arm.visualizer is not None
    plant, scene_graph, instance, visualizer = arm
    assert plant.num_positions(instance) == 2
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.ForcedPublish(context)
    assert meshcat.HasPath("/drake/visualizer/two_link_arm")


def test_pyproject_ships_the_models_and_every_subpackage():
    root = Path(__file__).resolve().parents[2]
    config = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"]["drake_mpfc.models"] == "models"
    assert "drake_mpfc.models" in config["packages"]
    assert "*" in config["package-data"]["drake_mpfc.models"]
    subpackages = {".".join(d.relative_to(root).parts) for d in (root / "drake_mpfc").rglob("*")
                   if d.is_dir() and d.name != "__pycache__"}
    missing = subpackages - set(config["packages"])
    assert not missing, f"pyproject [tool.setuptools] packages misses {sorted(missing)}"
    assert (root / "models" / "package.xml").is_file()
