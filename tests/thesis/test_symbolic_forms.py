"""The thesis's symbolic systems and paths equal the numeric plant models and paths."""

import numpy as np
import pytest

from drake_mpfc.design.symbolic_systems import SymbolicPath
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.ship import ShipModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel
from drake_mpfc.thesis.car import car_system
from drake_mpfc.thesis.robot import robot_path, symbolic_robot_path, two_link_arm_system
from drake_mpfc.thesis.ship import ship_path, ship_system, symbolic_ship_path

SHIP = ShipModel()
ARM = TwoLinkArmModel()


def test_symbolic_plants_equal_plant_models():
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 3, (100, 4))
    for system, model, u_scale in ((ship_system(SHIP), SHIP, 1.0),
                                   (two_link_arm_system(ARM), ARM, 3000.0)):
        u = u_scale * rng.uniform(-1, 1, (100, model.nu))
        f = system.f_numeric(x, u)
        np.testing.assert_allclose(f, model.f(x, u), rtol=1e-12, atol=1e-12 * np.abs(f).max())
        np.testing.assert_array_equal(system.h_numeric(x), model.h(x))
    car = CarModel()
    u = rng.uniform(car.input_bounds.lower, car.input_bounds.upper, (100, 2))
    np.testing.assert_allclose(car_system(car).f_numeric(x[:, :3], u), car.f(x[:, :3], u),
                               rtol=1e-12, atol=1e-12)


def test_symbolic_paths_equal_paths():
    for sym_path, path in ((symbolic_robot_path(), robot_path()),
                           (symbolic_ship_path(), ship_path())):
        theta = np.linspace(*path.domain, 57)
        np.testing.assert_allclose(sym_path.derivatives(theta, 3), path.derivatives(theta, 3),
                                   rtol=1e-12, atol=1e-12)
    with pytest.raises(TypeError, match="symbolically"):
        from drake_mpfc.thesis.car import car_path  # uses jets.derivative: not symbolic
        SymbolicPath.from_function_path(car_path())
