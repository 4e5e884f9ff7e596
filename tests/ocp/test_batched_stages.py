"""RK4 sensitivities with the stage Jacobians batched (``batched_stages``): the same Phi,
A = ∂Phi/∂x and B = ∂Phi/∂u as one linearisation per stage, with one ``linearize`` call
per substep, for the models that ask for it (the UR5's `MultibodyPlantModel`, a
`SymbolicPlantModel`)."""

from importlib import metadata

import numpy as np
import pytest

from drake_mpfc.ocp.shooting import rk4, rk4_with_sensitivities
from drake_mpfc.thesis.robot import two_link_arm_symbolic_model


class Counting:
    """``model``'s f and linearize, counted, with ``batched_stages`` set as given."""

    def __init__(self, model, batched: bool):
        self.model, self.batched_stages = model, batched
        self.calls = {"f": 0, "linearize": 0}

    def f(self, x, u):
        self.calls["f"] += 1
        return self.model.f(x, u)

    def linearize(self, x, u):
        self.calls["linearize"] += 1
        return self.model.linearize(x, u)


def _ur5():
    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        pytest.skip("the extra robots (example-robot-data) is not installed")
    from drake_mpfc.scenarios import ur5_path

    return ur5_path.tool_model()


MODELS = {"ur5": _ur5, "two_link_arm_symbolic": two_link_arm_symbolic_model}


@pytest.fixture(scope="module", params=sorted(MODELS))
def model(request):
    return MODELS[request.param]()


def _nodes(model, n, rng):
    """n states and inputs inside the model's finite bounds (half the range about the
    middle; ±1 where unbounded)."""
    def inside(box, size):
        lo = np.where(np.isfinite(box.lower), box.lower, -1.0)
        up = np.where(np.isfinite(box.upper), box.upper, 1.0)
        return 0.5 * (lo + up) + 0.5 * (up - lo) * rng.uniform(-0.5, 0.5, (n, size))

    return inside(model.state_bounds, model.nx), inside(model.input_bounds, model.nu)


@pytest.mark.parametrize("substeps", [1, 2])
def test_batched_stages_give_the_per_stage_sensitivities_with_one_call_a_substep(
        model, substeps):
    assert model.batched_stages
    rng = np.random.default_rng(3)
    n = 7
    x, u = _nodes(model, n, rng)
    h = np.r_[0.013, np.full(n - 1, 0.025)]  # a fixed grid's shorter first interval
    batched, plain = Counting(model, True), Counting(model, False)
    ours = rk4_with_sensitivities(batched, x, u, h, substeps)
    reference = rk4_with_sensitivities(plain, x, u, h, substeps)
    for a, b in zip(ours, reference):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    # the model itself takes the batched path
    for a, b in zip(rk4_with_sensitivities(model, x, u, h, substeps), ours):
        np.testing.assert_array_equal(a, b)
    assert batched.calls == {"f": 3 * substeps, "linearize": substeps}
    assert plain.calls == {"f": 0, "linearize": 4 * substeps}
    # Phi is RK4's: the stage points found by f alone are those of the per-stage path
    xs = rk4(model, x, u, h, substeps)
    np.testing.assert_allclose(ours[0], xs, rtol=1e-12, atol=1e-12 * np.abs(xs).max())
