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
