"""The plant model interface and the generic continuous-time plant `LeafSystem`.

A plant model holds the physical system once: x' = f(x, u), its exact Jacobians,
the output y = h(x) and its Jacobian, and the bounds of states and inputs. The OCP
core and the simulated `LeafSystem` use the same model object.

Every method is vectorised over leading axes: ``x`` has shape (..., nx), ``u``
(..., nu); ``f`` returns (..., nx), ``jacobians`` returns (A, B) of shapes
(..., nx, nx) and (..., nx, nu), ``h`` (..., ny), ``output_jacobian`` (..., ny, nx).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass, fields

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


@dataclass(frozen=True)
class Box:
    """Componentwise bounds lower <= w <= upper (entries may be +-inf)."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        lower = np.asarray(self.lower, dtype=float).reshape(-1)
        upper = np.asarray(self.upper, dtype=float).reshape(-1)
        if lower.shape != upper.shape:
            raise ValueError(f"Box bounds of different sizes: {lower.shape} vs {upper.shape}")
        if np.any(np.isnan(lower)) or np.any(np.isnan(upper)):
            raise ValueError("Box bounds must not be NaN")
        if np.any(lower > upper):
            bad = np.flatnonzero(lower > upper)
            raise ValueError(f"Box bounds inverted at components {bad.tolist()}: "
                             f"lower={lower[bad].tolist()} > upper={upper[bad].tolist()}")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @staticmethod
    def unbounded(n: int) -> Box:
        return Box(np.full(n, -np.inf), np.full(n, np.inf))

    @property
    def size(self) -> int:
        return self.lower.size

    def violation(self, w) -> np.ndarray:
        """Largest violation of the bounds along the last axis (0 where inside)."""
        w = np.asarray(w, dtype=float)
        return np.max(np.maximum(np.maximum(self.lower - w, w - self.upper), 0.0), axis=-1)

    def clip(self, w) -> np.ndarray:
        return np.clip(w, self.lower, self.upper)


def check_last_axis(w, n: int, name: str) -> np.ndarray:
    """w as a float array of shape (..., n), or a ValueError naming it."""
    w = np.asarray(w, dtype=float)
    if w.ndim == 0 or w.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}), got {w.shape}")
    return w


def check_vector(w, n: int, name: str, names: Iterable[str] | None = None) -> np.ndarray:
    """w as a finite float vector of size n, or a ValueError naming it (and its entries)."""
    w = np.asarray(w, dtype=float).reshape(-1)
    if w.size != n:
        entries = "" if names is None else f" {tuple(names)}"
        raise ValueError(f"{name} must have {n} entries{entries}, got {w.size}")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"{name} must be finite, got {w.tolist()}")
    return w


def broadcast_pair(a, b, na: int, nb: int, name_a: str = "x", name_b: str = "u"):
    """a, b as float arrays of shapes S + (na,), S + (nb,) over their common leading shape S."""
    a = check_last_axis(a, na, name_a)
    b = check_last_axis(b, nb, name_b)
    if a.shape[:-1] == b.shape[:-1]:  # the OCP's hot path: nothing to broadcast
        return a, b
    lead = np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    return np.broadcast_to(a, lead + (na,)), np.broadcast_to(b, lead + (nb,))


def selection_output(x, indices: tuple[int, ...], nx: int) -> np.ndarray:
    """The output y = (x_i for i in indices) of states x of shape (..., nx)."""
    return check_last_axis(x, nx, "x")[..., list(indices)]


def selection_output_jacobian(x, indices: tuple[int, ...], nx: int) -> np.ndarray:
    """∂y/∂x of `selection_output`: rows ``indices`` of the identity, (..., len(indices), nx)."""
    x = check_last_axis(x, nx, "x")
    C = np.eye(nx)[list(indices)]
    return np.broadcast_to(C, x.shape[:-1] + C.shape).copy()


def check_parameters(params, positive: Iterable[str] = (),
                     finite: Iterable[str] | None = None) -> None:
    """Validate the fields of a parameter dataclass (call it in ``__post_init__``).

    Every field must be a real number (TypeError); the fields in ``finite`` (by default
    all) must be finite and those in ``positive`` finite and > 0 (ValueError naming
    ``Class.field``).
    """
    cls = type(params).__name__
    names = [field.name for field in fields(params)]
    positive = set(positive)
    finite = (set(names) if finite is None else set(finite)) | positive
    unknown = finite - set(names)
    if unknown:
        raise ValueError(f"{cls} has no fields {sorted(unknown)}")
    for name in names:
        value = getattr(params, name)
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise TypeError(f"{cls}.{name} must be a real number, got {type(value).__name__}")
        if name in finite and not math.isfinite(value):
            raise ValueError(f"{cls}.{name} must be finite, got {value}")
        if name in positive and not value > 0:
            raise ValueError(f"{cls}.{name} must be positive, got {value}")


def parameters_or_default(params, cls: type):
    """``params``, or ``cls()`` where it is None; a TypeError where it is not a ``cls``."""
    params = cls() if params is None else params
    if not isinstance(params, cls):
        raise TypeError(f"params must be {cls.__name__}, got {type(params).__name__}")
    return params


class PlantModel:
    """Base class of plant models x' = f(x, u), y = h(x).

    Subclasses set ``nx``, ``nu``, ``ny``, ``state_names``, ``input_names``,
    ``state_bounds`` and ``input_bounds`` and implement ``f`` and ``jacobians``;
    they override ``h``/``output_jacobian`` where the output is not the state. A model
    with parameters sets ``parameters_type`` (a dataclass); this constructor stores
    ``params``, or that type's defaults where it is None, as ``self.params``.
    """

    parameters_type: type | None = None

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

    def h(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float)

    def output_jacobian(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return np.broadcast_to(np.eye(self.nx), x.shape[:-1] + (self.nx, self.nx)).copy()

    def check_state(self, x, name: str = "x") -> np.ndarray:
        """Return x as a finite float vector of size nx, or raise a clear ValueError."""
        return check_vector(x, self.nx, name, self.state_names)

    def check_input(self, u, name: str = "u") -> np.ndarray:
        """Return u as a finite float vector of size nu, or raise a clear ValueError."""
        return check_vector(u, self.nu, name, self.input_names)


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
        x = context.get_continuous_state_vector().CopyToVector()
        u = self._control.Eval(context)
        derivatives.get_mutable_vector().SetFromVector(self.model.f(x, u))

    def _calc_output(self, context, output):
        x = context.get_continuous_state_vector().CopyToVector()
        output.SetFromVector(self.model.h(x))
