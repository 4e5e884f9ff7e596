"""Checks of plant models for their tests and for users writing their own models.

A model for the OCP core (a `PlantModel` or anything with ``nx``, ``nu``, ``f`` and
``jacobians``, optionally ``linearize``, ``ny``, ``h`` and ``output_jacobian``) is
right when its Jacobians agree with central differences of ``f`` and ``h``, when its
vectorised evaluation equals the per-sample one, and when its system integrates to
the solution of x' = f(x, u). Each check raises an AssertionError saying what is off.

    from drake_mpfc.testing import check_model_jacobians, check_vectorised, random_points

    x, u = random_points(model, 100, rng=0)
    check_model_jacobians(model, x, u)
    check_vectorised(model, x.reshape(10, 10, -1), u.reshape(10, 10, -1))
"""

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.integrate import solve_ivp

from drake_mpfc.bounds import Box, broadcast_pair


def central_differences(fun, w, rel: float = 1e-6) -> np.ndarray:
    """∂fun/∂w by central differences along the last axis of w, shape fun(w).shape + (n,).

    ``fun`` is vectorised over the leading axes of w; the step of entry w_j is
    rel * max(1, |w_j|), so the truncation and round-off errors are both O(rel^2)
    relative to the scale of w.
    """
    w = np.asarray(w, dtype=float)
    step = rel * np.maximum(1.0, np.abs(w))
    columns = []
    for j in range(w.shape[-1]):
        dw = np.zeros_like(w)
        dw[..., j] = step[..., j]
        columns.append((fun(w + dw) - fun(w - dw)) / (2.0 * step[..., j, None]))
    return np.stack(columns, axis=-1)


def assert_jacobian_close(J, J_fd, rtol: float = 1e-6) -> None:
    """|J - J_fd| <= rtol (|J| + max|J|) entrywise, the max over each matrix (last two axes).

    The matrix's largest entry sets the scale, so entries that vanish analytically
    are held to rtol times that scale rather than to zero.
    """
    J, J_fd = np.asarray(J, dtype=float), np.asarray(J_fd, dtype=float)
    if J.shape != J_fd.shape:
        raise AssertionError(f"Jacobian of shape {J.shape}, finite differences {J_fd.shape}")
    error = np.abs(J - J_fd)
    scale = np.max(np.abs(J), axis=(-2, -1), keepdims=True)
    bad = ~(error <= rtol * (np.abs(J) + scale))
    if np.any(bad):
        where = np.unravel_index(np.argmax(np.where(bad, error, -1.0)), J.shape)
        raise AssertionError(
            f"{np.count_nonzero(bad)} Jacobian entries differ from finite differences; "
            f"worst at {tuple(int(i) for i in where)}: {J[where]} vs {J_fd[where]} "
            f"(rtol {rtol})")


def random_points(model, n: int, rng=0, state_box=None, input_box=None):
    """n states and inputs drawn uniformly, shapes (n, nx) and (n, nu).

    The boxes (a `Box` or a pair (lower, upper)) default to the model's state and
    input bounds and must be finite; ``rng`` is a seed or a numpy Generator (states
    are drawn first, then inputs).
    """
    rng = np.random.default_rng(rng)
    x = _uniform(rng, model.state_bounds if state_box is None else state_box, n, model.nx,
                 "state_box")
    u = _uniform(rng, model.input_bounds if input_box is None else input_box, n, model.nu,
                 "input_box")
    return x, u


def _uniform(rng, box, n, size, name):
    box = box if isinstance(box, Box) else Box(*box)
    if box.size != size:
        raise ValueError(f"{name} has {box.size} components, the model {size}")
    if not (np.all(np.isfinite(box.lower)) and np.all(np.isfinite(box.upper))):
        raise ValueError(f"{name} must be finite to sample from it; give one explicitly")
    return rng.uniform(box.lower, box.upper, size=(n, size))


def check_model_jacobians(model, x, u, rtol: float = 1e-6) -> None:
    """Check ``jacobians`` (and ``linearize``, ``output_jacobian`` where the model has them).

    At states x (..., nx) and inputs u (..., nu) broadcast together: shapes
    (..., nx, nx), (..., nx, nu), (..., ny, nx), and every Jacobian against
    `central_differences` of ``f`` or ``h`` with `assert_jacobian_close` at ``rtol``;
    ``linearize``'s f must equal ``f`` to round-off.
    """
    x, u = broadcast_pair(x, u, model.nx, model.nu)
    lead = x.shape[:-1]
    A_fd = central_differences(lambda xx: model.f(xx, u), x)
    B_fd = central_differences(lambda uu: model.f(x, uu), u)
    shapes = (lead + (model.nx, model.nx), lead + (model.nx, model.nu))
    A, B = model.jacobians(x, u)
    _check_shapes("jacobians", (A, B), shapes)
    assert_jacobian_close(A, A_fd, rtol)
    assert_jacobian_close(B, B_fd, rtol)
    if hasattr(model, "linearize"):
        f, A, B = model.linearize(x, u)
        _check_shapes("linearize", (f, A, B), (lead + (model.nx,),) + shapes)
        np.testing.assert_allclose(f, model.f(x, u), rtol=1e-12, atol=0.0,
                                   err_msg="linearize's f differs from f")
        assert_jacobian_close(A, A_fd, rtol)
        assert_jacobian_close(B, B_fd, rtol)
    if hasattr(model, "output_jacobian"):
        C = model.output_jacobian(x)
        _check_shapes("output_jacobian", (C,), (lead + (model.ny, model.nx),))
        assert_jacobian_close(C, central_differences(model.h, x), rtol)


def check_vectorised(model, x, u) -> None:
    """Evaluation over leading axes S equals the per-sample one, to the last bit.

    x has shape S + (nx,), u S + (nu,). Checks the shapes and every sample of ``f``,
    ``jacobians`` and, where the model has them, ``linearize``, ``h`` and
    ``output_jacobian``; and that one input broadcast against all states gives what
    the input repeated gives.
    """
    x, u = broadcast_pair(x, u, model.nx, model.nu)
    lead = x.shape[:-1]
    if not lead:
        raise ValueError("check_vectorised needs at least one leading axis")

    def evaluate(x, u):
        values = {"f": (model.f(x, u),), "jacobians": model.jacobians(x, u)}
        if hasattr(model, "linearize"):
            values["linearize"] = model.linearize(x, u)
        if hasattr(model, "h"):
            values["h"] = (model.h(x),)
        if hasattr(model, "output_jacobian"):
            values["output_jacobian"] = (model.output_jacobian(x),)
        return values

    nx, nu, ny = model.nx, model.nu, getattr(model, "ny", None)
    shapes = {"f": ((nx,),), "jacobians": ((nx, nx), (nx, nu)),
              "linearize": ((nx,), (nx, nx), (nx, nu)), "h": ((ny,),),
              "output_jacobian": ((ny, nx),)}
    batch = evaluate(x, u)
    for name, arrays in batch.items():
        _check_shapes(name, arrays, tuple(lead + s for s in shapes[name]))
    for i in np.ndindex(lead):
        for name, arrays in evaluate(x[i], u[i]).items():
            for k, (whole, sample) in enumerate(zip(batch[name], arrays)):
                np.testing.assert_array_equal(
                    whole[i], sample, err_msg=f"{name}[{k}] of the batch at {i} vs the sample")
    u0 = u[(0,) * len(lead)]
    repeated = evaluate(x, np.broadcast_to(u0, u.shape))
    for name, arrays in evaluate(x, u0).items():
        for k, (one, many) in enumerate(zip(arrays, repeated[name])):
            np.testing.assert_array_equal(
                one, many, err_msg=f"{name}[{k}] with one input broadcast vs repeated")


class SimulationComparison(NamedTuple):
    """What `simulate_against_solve_ivp` compared."""

    x: np.ndarray
    """The simulated state at the final time."""
    x_reference: np.ndarray
    """solve_ivp's state at the final time."""
    y: np.ndarray | None
    """The system's ``output`` port at the final time (None where it has none)."""


def simulate_against_solve_ivp(add_plant: Callable, model, x0, u, t_final: float, *,
                               input_port: str = "control", max_step: float | None = None,
                               rtol: float = 1e-6, atol: float = 0.0) -> SimulationComparison:
    """Simulate a plant system under a constant input and compare it with solve_ivp on f.

    ``add_plant(builder)`` adds the system (continuous state x, an input port
    ``input_port`` for u and an output port ``state``) and returns it; the helper
    sets its state to x0, integrates to ``t_final`` with Drake's RK5 at accuracy
    1e-12 (steps at most ``max_step``, default t_final/50) and checks the final state
    against DOP853 on x' = model.f(x, u) at tolerances 1e-12, within rtol and atol.
    """
    x0, u = np.asarray(x0, dtype=float), np.asarray(u, dtype=float)
    builder = DiagramBuilder()
    plant = add_plant(builder)
    source = builder.AddSystem(ConstantVectorSource(u))
    builder.Connect(source.get_output_port(), plant.GetInputPort(input_port))
    simulator = Simulator(builder.Build())
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    context.SetContinuousState(x0)
    ResetIntegratorFromFlags(simulator, "runge_kutta5",
                             t_final / 50 if max_step is None else max_step)
    simulator.get_mutable_integrator().set_target_accuracy(1e-12)
    simulator.AdvanceTo(t_final)
    x = plant.GetOutputPort("state").Eval(context)
    y = plant.GetOutputPort("output").Eval(context) if plant.HasOutputPort("output") else None
    reference = solve_ivp(lambda t, x: model.f(x, u), (0.0, t_final), x0, method="DOP853",
                          rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x, reference.y[:, -1], rtol=rtol, atol=atol,
                               err_msg="simulated state vs solve_ivp")
    return SimulationComparison(x, reference.y[:, -1], y)


def _check_shapes(name, arrays, shapes):
    got = tuple(np.shape(a) for a in arrays)
    if len(arrays) != len(shapes) or got != tuple(shapes):
        raise AssertionError(f"{name} returned shapes {got}, expected {tuple(shapes)}")
