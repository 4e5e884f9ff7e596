"""Timing laws: the virtual path-parameter dynamics z' = l(z, v).

A timing law decides how the path parameter θ = z1 evolves; the controller steers
it through the virtual input v. Two families are used in the thesis:

- the first-order law θ' = g(θ, v) = -λθ + v of the state-space MPFC (5.3), Section
  5.1.4, and
- the integrator chain θ^(r+1) = v of (4.12), z = (θ, θ', ..., θ^(r)), used by the
  output MPFC (5.17), the flatness-based feedforward (4.57) and the followability
  analysis.

Both are linear, z' = A z + B v, θ = C z. A `TimingLaw` is a model (vectorised
``f`` and exact ``jacobians``, like a plant model); `TimingLawSystem` simulates one
as a Drake `LeafSystem`, so the augmented system (5.17) is a plant and a timing law
wired side by side in a Diagram.

Shapes: ``z`` is (..., nz) and ``v`` is (..., 1), leading axes broadcast (e.g. over
the nodes of a prediction horizon); ``f`` returns (..., nz), ``jacobians`` returns
A (..., nz, nz) and B (..., nz, 1).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_mpfc.bounds import Box, check_last_axis, check_scalar, check_vector


class TimingLaw:
    """Base class of timing laws z' = l(z, v), θ = z1, with a scalar virtual input v.

    Subclasses set ``nz`` and ``state_names`` and implement ``f`` and ``jacobians``.
    """

    nz: int
    nv: int = 1
    state_names: tuple[str, ...]

    @property
    def nx(self) -> int:
        """nz under the model protocol's name, so a timing law stacks like a plant (5.17)."""
        return self.nz

    @property
    def nu(self) -> int:
        return self.nv

    def f(self, z, v) -> np.ndarray:  # pragma: no cover - abstract
        """z' = l(z, v), shape (..., nz)."""
        raise NotImplementedError

    def jacobians(self, z, v) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        """(∂l/∂z, ∂l/∂v) of shapes (..., nz, nz) and (..., nz, 1)."""
        raise NotImplementedError

    def theta(self, z) -> np.ndarray:
        """The path parameter θ = C z = z1 (4.12b), shape (...)."""
        return check_last_axis(z, self.nz, "z", scalar=True)[..., 0]

    def check_state(self, z, name: str = "z") -> np.ndarray:
        """Return z as a finite float vector of size nz, or raise a clear ValueError."""
        return check_vector(z, self.nz, name, self.state_names)

    def check_input(self, v, name: str = "v") -> np.ndarray:
        """Return v as a finite float vector of size 1, or raise a clear ValueError."""
        return check_vector(v, self.nv, name)

    def state_bounds(self, theta0: float, theta1: float = 0.0) -> Box:
        """The set Z of (4.13) consistent with the path's domain, as a box.

        Here θ in [θ0, θ1] and every other state is free; `IntegratorChainTimingLaw`
        adds θ' >= 0. For the first-order law θ is the only state and forward motion
        is a property of g instead (see `FirstOrderTimingLaw.check_forward_motion`).
        """
        theta0 = check_scalar(theta0, "theta0")
        theta1 = check_scalar(theta1, "theta1")
        if theta0 > theta1:
            raise ValueError(f"path domain inverted: theta0={theta0} > theta1={theta1}")
        lower = np.full(self.nz, -np.inf)
        upper = np.full(self.nz, np.inf)
        lower[0], upper[0] = theta0, theta1
        return Box(lower, upper)


class LinearTimingLaw(TimingLaw):
    """A timing law z' = A z + B v, θ = C z with constant A (nz × nz) and B (nz × 1)."""

    def __init__(self, A, B, state_names: tuple[str, ...] | None = None):
        A = np.array(A, dtype=float, ndmin=2)
        B = np.array(B, dtype=float).reshape(-1, 1)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ValueError(f"A must be square, got shape {A.shape}")
        if B.shape[0] != A.shape[0]:
            raise ValueError(f"B must have {A.shape[0]} rows like A, got shape {B.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ValueError("A and B must be finite")
        self.nz = A.shape[0]
        if state_names is None:
            state_names = tuple(f"z{i + 1}" for i in range(self.nz))
        if len(state_names) != self.nz:
            raise ValueError(f"state_names must have {self.nz} entries, got {len(state_names)}")
        self.state_names = tuple(state_names)
        A.setflags(write=False)
        B.setflags(write=False)
        self._A, self._B = A, B
        C = np.zeros((1, self.nz))
        C[0, 0] = 1.0
        C.setflags(write=False)
        self._C = C

    @property
    def A(self) -> np.ndarray:
        return self._A

    @property
    def B(self) -> np.ndarray:
        return self._B

    @property
    def C(self) -> np.ndarray:
        """θ = C z = z1 (4.12b)."""
        return self._C

    def f(self, z, v) -> np.ndarray:
        z = check_last_axis(z, self.nz, "z", scalar=True)
        v = check_last_axis(v, 1, "v", scalar=True)
        return z @ self._A.T + v @ self._B.T

    def jacobians(self, z, v) -> tuple[np.ndarray, np.ndarray]:
        return self.linearize(z, v)[1:]

    def constant_jacobians(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B): the law is linear, so shooting uses RK4's constant interval map."""
        return self._A, self._B

    def linearize(self, z, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, A, B) broadcast over the leading axes of z and v."""
        z = check_last_axis(z, self.nz, "z", scalar=True)
        v = check_last_axis(v, 1, "v", scalar=True)
        f = z @ self._A.T + v @ self._B.T
        lead = f.shape[:-1]
        A = np.broadcast_to(self._A, lead + self._A.shape).copy()
        B = np.broadcast_to(self._B, lead + self._B.shape).copy()
        return f, A, B

    def discretize(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation z+ = Ad z + Bd v over a step h > 0."""
        h = check_scalar(h, "h")
        if h <= 0.0:
            raise ValueError(f"step h must be positive, got {h}")
        n = self.nz
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = self._A
        M[:n, n:] = self._B
        E = scipy.linalg.expm(M * h)
        return E[:n, :n], E[:n, n:]


class FirstOrderTimingLaw(LinearTimingLaw):
    """The first-order timing law θ' = g(θ, v) = -λθ + v of Section 5.1.4 (below (5.14)).

    Erratum: the thesis prints λ = -10^-3 there, but Assumption 5.2 needs g > 0 on
    [θ0, 0); with the end input v_E = 0 that holds only for λ > 0 (the thesis's own
    Fig. 5.3 uses θ' = -λθ > 0), so the default is λ = +10^-3. Any finite λ is
    accepted; `check_forward_motion` tells whether Assumption 5.2 holds.
    """

    def __init__(self, lam: float = 1e-3):
        lam = check_scalar(lam, "lam")
        super().__init__([[-lam]], [[1.0]], state_names=("theta",))
        self.lam = lam

    def __repr__(self) -> str:
        return f"FirstOrderTimingLaw(lam={self.lam!r})"

    def g(self, theta, v) -> np.ndarray:
        """θ' = -λθ + v, vectorised over broadcast shapes of θ and v."""
        return -self.lam * np.asarray(theta, dtype=float) + np.asarray(v, dtype=float)

    def forward_motion_violation(self, theta0: float, v: float,
                                 theta1: float = 0.0) -> tuple[float, float] | None:
        """Where g(θ, v) <= 0 on [θ0, θ1), as (θ, g(θ, v)), or None if g > 0 there.

        g is affine in θ, so its infimum over [θ0, θ1) is at an end: g(θ0, v) must be
        positive and g(θ1, v) non-negative (θ1 itself is excluded, so g(θ1) = 0 is
        allowed: the end point p(0) may be an equilibrium).
        """
        theta0 = check_scalar(theta0, "theta0")
        theta1 = check_scalar(theta1, "theta1")
        v = check_scalar(v, "v")
        if theta0 >= theta1:
            raise ValueError(f"need theta0 < theta1, got theta0={theta0}, theta1={theta1}")
        g0 = float(self.g(theta0, v))
        if g0 <= 0.0:
            return theta0, g0
        g1 = float(self.g(theta1, v))
        if g1 < 0.0:
            # Affine: the zero crossing lies inside (θ0, θ1); report it.
            theta_zero = theta0 + (theta1 - theta0) * g0 / (g0 - g1)
            return theta_zero, 0.0
        return None

    def check_forward_motion(self, theta0: float, v: float, theta1: float = 0.0) -> None:
        """Raise ValueError if g(θ, v) <= 0 somewhere on [θ0, θ1) (Assumption 5.2).

        Since g increases with v, checking the smallest admissible input (e.g. the
        end input v_E or the lower bound of V) covers every v in V.
        """
        bad = self.forward_motion_violation(theta0, v, theta1)
        if bad is not None:
            theta, g = bad
            raise ValueError(
                f"timing law θ' = -λθ + v with λ={self.lam:g}, v={float(v):g} violates "
                f"Assumption 5.2: g(θ, v) = {g:g} <= 0 at θ = {theta:g} in "
                f"[{float(theta0):g}, {float(theta1):g}); choose λ > 0 or a larger v")

    def satisfies_assumption_5_2(self, theta0: float, v_lower: float,
                                 theta1: float = 0.0) -> bool:
        """True if g(θ, v) > 0 for all θ in [θ0, θ1) and all v >= v_lower."""
        return self.forward_motion_violation(theta0, v_lower, theta1) is None


class IntegratorChainTimingLaw(LinearTimingLaw):
    """The integrator chain θ^(order) = v of (4.12), z = (θ, θ', ..., θ^(order-1)).

    ``order`` is r^ + 1 in the thesis's notation, the number of states: order 1 is
    θ' = v, order 2 is θ'' = v (robot and ship, Section 5.2), order 3 is θ''' = v
    (Example 4.2, Van de Vusse feedforward). A and B are the Brunovsky matrices
    (4.12c): A has ones on its superdiagonal, B = (0, ..., 0, 1)^T.
    """

    def __init__(self, order: int):
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)):
            raise TypeError(f"order must be an integer, got {order!r}")
        order = int(order)
        if order < 1:
            raise ValueError(f"order must be >= 1 (θ^(order) = v), got {order}")
        A = np.eye(order, k=1)
        B = np.zeros((order, 1))
        B[-1, 0] = 1.0
        names = ("theta", "theta_dot", "theta_ddot") + tuple(
            f"theta_d{k}" for k in range(3, order))
        super().__init__(A, B, state_names=names[:order])
        self.order = order

    def __repr__(self) -> str:
        return f"IntegratorChainTimingLaw(order={self.order})"

    def state_bounds(self, theta0: float, theta1: float = 0.0) -> Box:
        """Z of (4.13): [θ0, θ1] × [0, ∞) × R^(order-2), i.e. θ on the domain, θ' >= 0."""
        box = super().state_bounds(theta0, theta1)
        if self.nz > 1:
            lower = box.lower.copy()
            lower[1] = 0.0
            box = Box(lower, box.upper)
        return box


class TimingLawSystem(LeafSystem):
    """A `TimingLaw` as a continuous-time Drake system, z' = l(z, v).

    @system
    name: TimingLawSystem
    input_ports:
    - v
    output_ports:
    - z
    @endsystem

    ``v`` is the virtual input (size 1), ``z`` the path state (size nz), with θ = z1.
    The default initial state is ``z0`` (zeros if not given); `set_path_state`
    changes it in a context. A non-finite v on the input port raises a ValueError.
    """

    def __init__(self, law: TimingLaw, z0=None):
        super().__init__()
        if not isinstance(law, TimingLaw):
            raise TypeError(f"law must be a TimingLaw, got {type(law).__name__}")
        self.law = law
        z0 = np.zeros(law.nz) if z0 is None else law.check_state(z0, "z0")
        self._v = self.DeclareVectorInputPort("v", law.nv)
        state_index = self.DeclareContinuousState(BasicVector(z0), 0, 0, law.nz)
        self._z = self.DeclareStateOutputPort("z", state_index)

    def get_v_input_port(self):
        return self._v

    def get_z_output_port(self):
        return self._z

    def set_path_state(self, context, z) -> None:
        """Set z in ``context`` (this system's context or the root context of a Diagram)."""
        z = self.law.check_state(z)
        self.GetMyMutableContextFromRoot(context).SetContinuousState(z)

    def get_path_state(self, context) -> np.ndarray:
        """z from ``context`` (this system's context or the root context of a Diagram)."""
        own = self.GetMyContextFromRoot(context)
        return own.get_continuous_state_vector().CopyToVector()

    def DoCalcTimeDerivatives(self, context, derivatives):
        z = context.get_continuous_state_vector().CopyToVector()
        v = self._v.Eval(context)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"TimingLawSystem: input port 'v' holds a non-finite value "
                             f"{np.asarray(v).tolist()} at t = {context.get_time():g}")
        derivatives.get_mutable_vector().SetFromVector(self.law.f(z, v))
