"""The plant model interface and the generic continuous-time plant `LeafSystem`.

A plant model holds the physical system once: x' = f(x, u), its exact Jacobians,
the output y = h(x) and its Jacobian, and the bounds of states and inputs. The OCP
core and the simulated `LeafSystem` use the same model object.

Every method is vectorised over leading axes: ``x`` has shape (..., nx), ``u``
(..., nu); ``f`` returns (..., nx), ``jacobians`` returns (A, B) of shapes
(..., nx, nx) and (..., nx, nu), ``h`` (..., ny), ``output_jacobian`` (..., ny, nx).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_mpfc.bounds import (
    Box,
    NonFiniteStateError,
    broadcast_pair,
    check_last_axis,
    check_vector,
    parameters_or_default,
)


def selection_output(x, indices: tuple[int, ...], nx: int) -> np.ndarray:
    """The output y = (x_i for i in indices) of states x of shape (..., nx)."""
    return check_last_axis(x, nx, "x")[..., list(indices)]


def selection_output_jacobian(x, indices: tuple[int, ...], nx: int) -> np.ndarray:
    """∂y/∂x of `selection_output`: rows ``indices`` of the identity, (..., len(indices), nx)."""
    x = check_last_axis(x, nx, "x")
    C = np.eye(nx)[list(indices)]
    return np.broadcast_to(C, x.shape[:-1] + C.shape).copy()


def central_differences(jacobian, w, rel: float = 1e-5) -> np.ndarray:
    """∂J/∂w_k of a Jacobian function J(w) (..., r, n) by central differences, step
    rel * (1 + |w_k|): shape (..., r, n, n), [..., i, j, k] = ∂J_ij/∂w_k. All 2 n
    perturbed points in one vectorised call."""
    n = w.shape[-1]
    step = rel * (1.0 + np.abs(w))                                   # (..., n)
    E = np.eye(n)
    wp = w[..., None, :] + np.concatenate([E, -E])[..., :, :] * np.concatenate(
        [step, step], axis=-1)[..., :, None]                         # (..., 2n, n)
    J = jacobian(wp)                                                 # (..., 2n, r, n)
    d = (J[..., :n, :, :] - J[..., n:, :, :]) / (2.0 * step[..., :, None, None])
    return np.moveaxis(d, -3, -1)


class PlantModel:
    """Base class of plant models x' = f(x, u), y = h(x).

    Subclasses set ``nx``, ``nu``, ``ny``, ``state_names``, ``input_names``,
    ``state_bounds`` and ``input_bounds`` and implement ``f`` and ``jacobians``;
    they override ``h``/``output_jacobian`` where the output is not the state. A model
    with parameters sets ``parameters_type`` (a dataclass); this constructor stores
    ``params``, or that type's defaults where it is None, as ``self.params``.
    """

    parameters_type: type | None = None
    exact_derivatives: bool = False
    """True where the Jacobians are generated from f and h (`SymbolicPlantModel`): the
    problems then skip their finite-difference check of them (`check_jacobians`)."""
    batched_stages: bool = True
    """The RK4 sensitivities find the four stage points by ``f`` and linearise at all of
    them in one call (the multiple shooting of the OCP), where one ``linearize`` call on
    many points costs less than several on fewer. Measured (30 nodes, one RK4 step, least
    of 5 x 100 calls): the 2-DoF arm 0.30 against 0.41 ms, the car 0.17 against 0.19, the
    ship 0.20 against 0.23, the CSTR 0.19 against 0.23; the UR5's `MultibodyPlantModel`
    6.9 against 11.2 ms. False for a model whose ``f`` costs nearly a linearisation."""

    nx: int
    nu: int
    ny: int
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    state_bounds: Box
    input_bounds: Box

    def __init__(self, params=None):
        if self.parameters_type is not None:
            self.params = parameters_or_default(params, self.parameters_type)
        elif params is not None:
            raise TypeError(f"{type(self).__name__} takes no parameters")

    def f(self, x, u) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def broadcast(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """x, u over their common leading shape, last axes checked against nx, nu."""
        return broadcast_pair(x, u, self.nx, self.nu)

    def linearize(self, x, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, ∂f/∂x, ∂f/∂u) at (x, u); models that share work between them override it."""
        A, B = self.jacobians(x, u)
        return self.f(x, u), A, B

    def h(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float)

    def output_jacobian(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return np.broadcast_to(np.eye(self.nx), x.shape[:-1] + (self.nx, self.nx)).copy()

    # ---------------------------------------------------------------- output derivatives
    # The output MPFC (5.19) with e' = y' - p'(θ) θ' needs y' = (∂h/∂x) f and its
    # derivatives. Here they come from the exact f, A, B and ∂h/∂x, the second-order terms
    # from central differences of exact Jacobians; `SymbolicPlantModel` generates them all.

    def constant_output_jacobian(self) -> np.ndarray | None:
        """C where y = C x (tested at random states), else None."""
        xs = np.random.default_rng(0).normal(size=(3, self.nx))
        C = self.output_jacobian(xs)
        return C[0] if np.allclose(C, C[0]) else None

    def output_rate(self, x, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """y' = (∂h/∂x) f(x, u) and (∂y'/∂x, ∂y'/∂u), shapes (..., ny), (..., ny, nx),
        (..., ny, nu)."""
        x, u = self.broadcast(x, u)
        f, A, B = self.linearize(x, u)
        C = self.output_jacobian(x)
        y_dot = np.einsum("...ij,...j->...i", C, f)
        y_x = C @ A + np.einsum("...ijk,...j->...ik", self.output_hessians(x), f)
        return y_dot, y_x, C @ B

    def output_hessians(self, x) -> np.ndarray:
        """∂²h_i/∂x_j∂x_k, shape (..., ny, nx, nx)."""
        x = np.asarray(x, dtype=float)
        return central_differences(self.output_jacobian, x)

    def output_curvature(self, x, lam) -> np.ndarray:
        """sum_i lam_i ∂²h_i/∂x², shape (..., nx, nx), for weights lam (..., ny)."""
        return np.einsum("...i,...ijk->...jk", lam, self.output_hessians(x))

    def output_rate_curvature(self, x, u, mu) -> np.ndarray:
        """sum_i mu_i ∂²y'_i/∂w² over w = (x, u), shape (..., nx+nu, nx+nu)."""
        x, u = self.broadcast(x, u)
        w = np.concatenate([x, u], axis=-1)

        def jac(wp):
            _, yx, yu = self.output_rate(wp[..., :self.nx], wp[..., self.nx:])
            return np.concatenate([yx, yu], axis=-1)

        H = np.einsum("...i,...ijk->...jk", mu, central_differences(jac, w))
        return 0.5 * (H + np.swapaxes(H, -1, -2))

    def system(self, x0=None) -> PlantSystem:
        """The model as a continuous-time Drake system (`PlantSystem`), initial state x0."""
        return PlantSystem(self, x0)

    def check_state(self, x, name: str = "x") -> np.ndarray:
        """Return x as a finite float vector of size nx, or raise a clear ValueError."""
        return check_vector(x, self.nx, name, self.state_names)

    def check_input(self, u, name: str = "u") -> np.ndarray:
        """Return u as a finite float vector of size nu, or raise a clear ValueError."""
        return check_vector(u, self.nu, name, self.input_names)


def _name(system) -> str:
    """A system's name, its class where Drake generated one."""
    name = system.get_name()
    return type(system).__name__ if not name or "@" in name else name


class PlantSystem(LeafSystem):
    """A `PlantModel` as a continuous-time Drake system.

    @system
    name: PlantSystem
    input_ports:
    - control
    output_ports:
    - state
    - output
    @endsystem

    ``output`` is y = h(x) (equal to the state where the model has no output map).
    A plant's system is a subclass that sets ``model_type``, the model built when
    none is given, and overrides `default_state` where x0 = 0 is not the default.
    """

    model_type: type[PlantModel] | None = None

    def __init__(self, model: PlantModel | None = None, x0=None):
        super().__init__()
        if model is None:
            if self.model_type is None:
                raise TypeError(f"{type(self).__name__} needs a model")
            model = self.model_type()
        self.model = model
        x0 = model.check_state(self.default_state(model) if x0 is None else x0, "x0")
        self._control = self.DeclareVectorInputPort("control", model.nu)
        state_index = self.DeclareContinuousState(BasicVector(x0), 0, 0, model.nx)
        self._state = self.DeclareStateOutputPort("state", state_index)
        self._output = self.DeclareVectorOutputPort(
            "output", model.ny, self._calc_output, {self.all_state_ticket()})

    @staticmethod
    def default_state(model: PlantModel) -> np.ndarray:
        """The initial state where none is given: x0 = 0."""
        return np.zeros(model.nx)

    def get_control_input_port(self):
        return self._control

    def get_state_output_port(self):
        return self._state

    def get_output_port_y(self):
        return self._output

    def set_state(self, context, x):
        context.SetContinuousState(self.model.check_state(x))

    def DoCalcTimeDerivatives(self, context, derivatives):
        """x' = f(x, u); `NonFiniteStateError` where it is not finite (an error-controlled
        integrator would otherwise shrink its step for ever on a NaN derivative)."""
        x = context.get_continuous_state_vector().CopyToVector()
        u = self._control.Eval(context)
        xdot = np.asarray(self.model.f(x, u), dtype=float)
        if not (np.all(np.isfinite(xdot)) and np.all(np.isfinite(x))):
            raise NonFiniteStateError(
                f"{_name(self)}: non-finite "
                f"{'state' if not np.all(np.isfinite(x)) else 'derivative'} at t = "
                f"{context.get_time():.6g}: x = {x.tolist()}, u = {np.asarray(u).tolist()}, "
                f"x' = {xdot.tolist()}")
        derivatives.get_mutable_vector().SetFromVector(xdot)

    def _calc_output(self, context, output):
        x = context.get_continuous_state_vector().CopyToVector()
        output.SetFromVector(self.model.h(x))
