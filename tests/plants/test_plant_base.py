"""The shared plant machinery: argument checks, parameter validation, selection outputs,
and the generic `PlantSystem` under the plants' thin subclasses."""

from dataclasses import dataclass

import numpy as np
import pytest

from drake_mpfc.bounds import check_parameters, check_vector, parameters_or_default
from drake_mpfc.plants.base import (
    PlantModel,
    PlantSystem,
    selection_output,
    selection_output_jacobian,
)
from drake_mpfc.plants.car import Car, CarModel
from drake_mpfc.plants.cstr import Cstr, CstrModel
from drake_mpfc.plants.ship import Ship, ShipModel, ShipParameters
from drake_mpfc.plants.van_de_vusse import VanDeVusse, VanDeVusseModel


@dataclass(frozen=True)
class Params:
    mass: float = 2.0
    offset: float = -1.0
    gain: float = 0.5

    def __post_init__(self):
        check_parameters(self, positive=("mass",), finite=("offset",))


def test_check_vector_returns_a_finite_flat_vector():
    w = check_vector([[1, 2, 3]], 3, "w")
    assert w.dtype == float and w.shape == (3,)
    np.testing.assert_array_equal(w, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"w must have 3 entries \('a', 'b', 'c'\), got 2"):
        check_vector([1.0, 2.0], 3, "w", ("a", "b", "c"))
    with pytest.raises(ValueError, match="w must have 3 entries, got 4"):
        check_vector(np.zeros(4), 3, "w")
    with pytest.raises(ValueError, match="w must be finite"):
        check_vector([1.0, np.inf, 0.0], 3, "w")


def test_check_parameters_names_the_field():
    Params(mass=1e-9, offset=-5.0, gain=-np.inf)  # gain is not checked
    for bad in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="Params.mass"):
            Params(mass=bad)
    with pytest.raises(ValueError, match="Params.offset must be finite"):
        Params(offset=np.nan)
    with pytest.raises(TypeError, match="Params.gain must be a real number"):
        Params(gain="0.5")
    with pytest.raises(TypeError, match="Params.mass"):
        Params(mass=True)

    @dataclass(frozen=True)
    class Misspelt:
        mass: float = 1.0

        def __post_init__(self):
            check_parameters(self, positive=("mas",))

    with pytest.raises(ValueError, match="no fields"):
        Misspelt()


def test_parameters_or_default_and_the_model_constructor():
    assert parameters_or_default(None, ShipParameters) == ShipParameters()
    params = ShipParameters(w=5.0)
    assert parameters_or_default(params, ShipParameters) is params
    with pytest.raises(TypeError, match="params must be ShipParameters, got dict"):
        parameters_or_default({"w": 5.0}, ShipParameters)
    assert ShipModel(params).params is params and ShipModel().params == ShipParameters()
    with pytest.raises(TypeError, match="params must be ShipParameters"):
        ShipModel(CarModel().params)
    with pytest.raises(TypeError, match="takes no parameters"):
        PlantModel(params)


def test_selection_output_is_a_linear_map_with_its_jacobian():
    x = np.random.default_rng(0).normal(size=(5, 2, 4))
    y = selection_output(x, (2, 0), 4)
    C = selection_output_jacobian(x, (2, 0), 4)
    assert y.shape == (5, 2, 2) and C.shape == (5, 2, 2, 4)
    np.testing.assert_array_equal(y, x[..., [2, 0]])
    np.testing.assert_array_equal(np.einsum("...ij,...j->...i", C, x), y)
    C[0, 0, 0, 0] = 7.0  # a copy, not a view of one shared matrix
    assert C[1, 0, 0, 0] == 0.0
    with pytest.raises(ValueError, match="shape"):
        selection_output(np.zeros(3), (0,), 4)
    with pytest.raises(ValueError, match="shape"):
        selection_output_jacobian(np.zeros((2, 5)), (0,), 4)


SYSTEMS = [(Car, CarModel, [1.0, -2.0, 0.3], [2.0, 0.1]),
           (Ship, ShipModel, [1.0, 2.0, 0.3, 0.01], [0.2]),
           (Cstr, CstrModel, [0.5, 350.0], [300.0]),
           (VanDeVusse, VanDeVusseModel, [3.0, 1.0, 110.0], [15.0, 108.0])]


@pytest.mark.parametrize("system_type, model_type, x0, u", SYSTEMS)
def test_plant_systems_start_at_x0_and_integrate_f(system_type, model_type, x0, u):
    model = model_type()
    system = system_type(model, x0=x0)
    assert system.model is model
    context = system.CreateDefaultContext()
    system.get_control_input_port().FixValue(context, u)
    np.testing.assert_array_equal(system.get_state_output_port().Eval(context), x0)
    np.testing.assert_array_equal(system.get_output_port_y().Eval(context), model.h(x0))
    np.testing.assert_array_equal(system.EvalTimeDerivatives(context).CopyToVector(),
                                  model.f(x0, u))
    assert isinstance(system_type().model, model_type)
    with pytest.raises(ValueError, match="x0"):
        system_type(x0=np.zeros(len(x0) + 1))


def test_default_initial_state_is_zero():
    # Cstr and VanDeVusse override it with their first set points (see their tests).
    for system in (Car(), Ship(), PlantSystem(ShipModel())):
        x = system.get_state_output_port().Eval(system.CreateDefaultContext())
        np.testing.assert_array_equal(x, np.zeros(system.model.nx))


def test_plant_system_needs_a_model():
    with pytest.raises(TypeError, match="needs a model"):
        PlantSystem()
    system = PlantSystem(ShipModel(), x0=np.ones(4))
    assert system.model.nx == 4
