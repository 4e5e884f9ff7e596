"""`MultibodyPlantModel`: any continuous-time URDF arm as a plant model with exact derivatives.

Checked against the `MultibodyPlant` itself at random states and inputs: the forward
dynamics (EvalTimeDerivatives with the actuation fixed), the tool point
(CalcPointsPositions), the Jacobians of f and h (AutoDiffXd), y' = J(q) v; the thesis's
arm through its URDF equals the hand-written model; bad input is refused at construction.
The variants cover a massless tool welded to a link (it takes a share of the link's
inertia) and a massless body with a joint (evaluated at two masses).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from drake_mpfc.plants.multibody import MultibodyPlantModel
from drake_mpfc.plants.two_link_arm import (
    TwoLinkArmToolModel,
    two_link_arm_urdf_path,
)
from drake_mpfc.testing import check_vectorised
from drake_mpfc.thesis.robot import PLANT_PARAMS

URDF = two_link_arm_urdf_path().read_text()

MASSLESS_TIP = """<link name="tip"/>
  <joint name="tip_weld" type="fixed">
    <parent link="link2"/><child link="tip"/><origin xyz="1 0 0.1" rpy="0.3 0 0"/>
  </joint>
</robot>"""


def _plant(urdf: str = URDF, time_step: float = 0.0, damping=None,
           finalize: bool = True) -> MultibodyPlant:
    plant = MultibodyPlant(time_step)
    Parser(plant).AddModelsFromString(urdf, "urdf")
    for name, d in (damping or {}).items():
        plant.GetMutableJointByName(name).set_default_damping(d)
    if finalize:
        plant.Finalize()
    return plant


def _variant(name: str) -> MultibodyPlant:
    """The arm, and variants that exercise what the thesis's arm lacks."""
    if name == "arm":
        return _plant()
    if name == "damped, massless tip":  # joint damping; a massless body as the tool
        return _plant(URDF.replace("</robot>", MASSLESS_TIP),
                      damping={"shoulder": 30.0, "elbow": 12.0})
    if name == "massless hub":  # a massless body with a joint: link1 welded to it
        hub = ('<link name="hub"/>\n  <joint name="hub_weld" type="fixed">\n'
               '    <parent link="hub"/><child link="link1"/>'
               '<origin xyz="0.05 0 0.02" rpy="0.1 0 0"/>\n  </joint>\n  ')
        urdf = URDF.replace('<parent link="base"/>\n    <child link="link1"/>',
                            '<parent link="base"/>\n    <child link="hub"/>')
        return _plant(urdf.replace('<joint name="shoulder"', hub + '<joint name="shoulder"', 1))
    if name == "under-actuated":  # the elbow passive
        start = URDF.index('<transmission type="SimpleTransmission" name="elbow_trans')
        end = URDF.index("</transmission>", start) + len("</transmission>")
        return _plant(URDF[:start] + URDF[end:])
    raise KeyError(name)


VARIANTS = {  # plant, tool frame, tool offset, output axes
    "arm": ("tool", (0.0, 0.0, 0.0), (0, 2)),
    "damped, massless tip": ("tip", (0.1, -0.2, 0.3), None),
    "under-actuated": ("tool", (-0.3, 0.05, 0.0), (2, 0)),
    "massless hub": ("tool", (0.0, 0.0, 0.0), (0, 2)),
}


@pytest.fixture(scope="module", params=list(VARIANTS))
def case(request):
    frame, offset, axes = VARIANTS[request.param]
    plant = _variant(request.param)
    model = MultibodyPlantModel(plant, frame, tool_offset=offset, output_axes=axes)
    return plant, model, np.asarray(offset), (0, 1, 2) if axes is None else axes


def _random(model, n, seed=0):
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.uniform(-np.pi, np.pi, (n, model.nv)),
                        rng.uniform(-4.0, 4.0, (n, model.nv))], axis=1)
    return x, rng.uniform(-4000.0, 4000.0, (n, model.nu))


def _close(a, b, tol=1e-9):
    """|a - b| <= tol (1 + max |b|): 1e-9 relative to the quantity's magnitude."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=0, atol=tol * (1.0 + np.abs(b).max()))


def test_forward_dynamics_equal_the_plants(case):
    plant, model, _, _ = case
    context = plant.CreateDefaultContext()
    x, u = _random(model, 12, seed=1)
    f = model.f(x, u)
    for k in range(len(x)):
        plant.SetPositionsAndVelocities(context, x[k])
        plant.get_actuation_input_port().FixValue(context, u[k])
        _close(f[k], plant.EvalTimeDerivatives(context).CopyToVector())
    _close(model.linearize(x, u)[0], f, 1e-15)


def test_the_output_is_the_tool_point_and_its_rate_the_point_velocity(case):
    plant, model, offset, axes = case
    context = plant.CreateDefaultContext()
    frame = plant.GetFrameByName(model.tool_frame_name)
    x, u = _random(model, 12, seed=2)
    y, (y_dot, _, y_u) = model.h(x), model.output_rate(x, u)
    for k in range(len(x)):
        plant.SetPositionsAndVelocities(context, x[k])
        p = plant.CalcPointsPositions(context, frame, offset.reshape(3, 1),
                                      plant.world_frame())[:, 0]
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame, offset, plant.world_frame(),
            plant.world_frame())
        _close(y[k], p[list(axes)])
        _close(y_dot[k], (J @ x[k, model.nv:])[list(axes)])
    assert np.all(y_u == 0.0)


def test_the_jacobians_equal_autodiff_of_the_plant(case):
    plant, model, offset, axes = case
    ad = plant.ToAutoDiffXd()
    context = ad.CreateDefaultContext()
    frame = ad.GetFrameByName(model.tool_frame_name)
    nx = model.nx
    x, u = _random(model, 6, seed=3)
    _, A, B = model.linearize(x, u)
    C = model.output_jacobian(x)
    _, y_x, _ = model.output_rate(x, u)
    for k in range(len(x)):
        w = InitializeAutoDiff(np.concatenate([x[k], u[k]]))[:, 0]
        ad.SetPositionsAndVelocities(context, w[:nx])
        ad.get_actuation_input_port().FixValue(context, w[nx:])
        d = ExtractGradient(ad.EvalTimeDerivatives(context).CopyToVector())
        _close(A[k], d[:, :nx])
        _close(B[k], d[:, nx:])
        p = ad.CalcPointsPositions(context, frame, offset.reshape(3, 1), ad.world_frame())
        _close(C[k], ExtractGradient(p[list(axes), 0])[:, :nx])
        J = ad.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame, offset, ad.world_frame(), ad.world_frame())
        y_dot = (J @ w[model.nv:nx])[list(axes)]
        _close(y_x[k], ExtractGradient(y_dot)[:, :nx])
        _close(model.h(x[k]), ExtractValue(p[list(axes), 0])[:, 0])


def test_evaluation_is_vectorised(case):
    _, model, _, _ = case
    x, u = _random(model, 12, seed=4)
    check_vectorised(model, x.reshape(3, 4, -1), u.reshape(3, 4, -1))


def test_a_node_not_finite_gives_nan_there_and_leaves_the_others(case):
    _, model, _, _ = case
    x, u = _random(model, 3, seed=6)
    bad = x.copy()
    bad[1, 0] = np.nan
    for got, ref in zip(model.linearize(bad, u), model.linearize(x, u), strict=True):
        assert np.all(np.isnan(got[1, model.nv:]))
        np.testing.assert_array_equal(got[[0, 2]], ref[[0, 2]])
    assert np.all(np.isnan(model.f(bad, u)[1, model.nv:]))


def test_the_thesis_arm_through_its_urdf_is_the_hand_written_model():
    """(5.21) with the URDF's g2 = 25 * 9.81 = 245.25 (`PLANT_PARAMS`) and the tool output
    (5.21g): f, A, B, h, ∂h/∂x, y' and its Jacobians, the output's second derivatives."""
    model = MultibodyPlantModel(_plant(), "tool", output_axes=(0, 2))
    ref = TwoLinkArmToolModel(PLANT_PARAMS)
    x, u = _random(model, 40, seed=5)
    for a, b in zip(model.linearize(x, u), ref.linearize(x, u), strict=True):
        _close(a, b)
    _close(model.h(x), ref.h(x))
    _close(model.output_jacobian(x), ref.output_jacobian(x))
    for a, b in zip(model.output_rate(x, u), ref.output_rate(x, u), strict=True):
        _close(a, b)
    _close(model.output_hessians(x), ref.output_hessians(x), 1e-7)  # ref: differences
    assert model.constant_output_jacobian() is None
    np.testing.assert_array_equal(model.state_bounds.lower, ref.state_bounds.lower)
    np.testing.assert_array_equal(model.state_bounds.upper, ref.state_bounds.upper)
    np.testing.assert_array_equal(model.input_bounds.upper, ref.input_bounds.upper)
    assert model.state_names == ("shoulder", "elbow", "shoulder_dot", "elbow_dot")
    assert model.input_names == ("shoulder_motor", "elbow_motor")
    assert model.exact_derivatives


def test_the_model_takes_a_frame_object_and_its_bounds_from_the_joint_limits():
    urdf = URDF.replace('<limit effort="4000" velocity="4.71238898038469"/>',
                        '<limit lower="-2" upper="2.5" effort="300" velocity="3"/>', 1)
    plant = _plant(urdf.replace('type="continuous"', 'type="revolute"', 1))
    model = MultibodyPlantModel(plant, plant.GetFrameByName("tool"))
    np.testing.assert_array_equal(model.state_bounds.lower, [-2, -np.inf, -3, -1.5 * np.pi])
    np.testing.assert_array_equal(model.state_bounds.upper, [2.5, np.inf, 3, 1.5 * np.pi])
    np.testing.assert_array_equal(model.input_bounds.upper, [300, 4000])
    assert model.ny == 3


@pytest.mark.parametrize("make, kwargs, error, message", [
    (lambda: _plant(finalize=False), {}, ValueError, "not finalised"),
    (lambda: _plant(time_step=1e-3), {}, ValueError, "discrete"),
    (_plant, dict(tool_frame="nowhere"), ValueError, "no frame named 'nowhere'"),
    (_plant, dict(tool_frame=_plant().GetFrameByName("tool")), ValueError,
     "belongs to another plant"),
    (_plant, dict(tool_frame=3), TypeError, "frame name or a Frame"),
    (_plant, dict(tool_offset=(0, 1)), ValueError, "3 finite numbers"),
    (_plant, dict(output_axes=(0, 3)), ValueError, "output_axes"),
    (_plant, dict(output_axes=(1, 1)), ValueError, "output_axes"),
    (lambda: _plant(URDF.replace('<joint name="base_weld" type="fixed">\n'
                                 '    <parent link="world"/>\n'
                                 '    <child link="base"/>\n'
                                 '    <origin xyz="0 0 0" rpy="0 0 0"/>\n'
                                 '  </joint>', "")),
     {}, ValueError, "quaternion_floating joint"),
    (lambda: _plant(URDF[:URDF.index("<transmission")] + "</robot>"), {}, ValueError,
     "no actuators"),
    (lambda: object(), {}, TypeError, "MultibodyPlant"),
])
def test_bad_input_is_refused_clearly(make, kwargs, error, message):
    kwargs = {"tool_frame": "tool", **kwargs}
    with pytest.raises(error, match=message):
        MultibodyPlantModel(make(), **kwargs)
