"""The thesis's paths: (5.14), (5.23), (4.48) and P1, P2 of Section 4.4.2."""

import numpy as np
import pytest

from drake_mpfc.thesis.car import car_path
from drake_mpfc.thesis.robot import robot_path
from drake_mpfc.thesis.ship import ship_path
from drake_mpfc.thesis.van_de_vusse import vdv_path_p1, vdv_path_p2


def test_car_path_formulas():
    alpha, beta, gamma, omega = 6.0, 5.0, 20.0, 0.35
    path = car_path()
    assert path.domain == (-30.0, 0.0)
    theta = np.linspace(-30.0, 0.0, 31)
    rho = -alpha * np.log(gamma / (beta + np.abs(theta))) * np.sin(omega * theta)
    drho = -alpha * (
        np.sin(omega * theta) / (beta + np.abs(theta))
        + np.log(gamma / (beta + np.abs(theta))) * omega * np.cos(omega * theta)
    )
    p = path(theta)
    np.testing.assert_allclose(p[:, 0], theta)
    np.testing.assert_allclose(p[:, 1], rho, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(p[:, 2], np.arctan(drho), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(path.derivatives(theta, 1)[1, :, 1], drho, rtol=1e-12, atol=1e-12)


def test_robot_and_ship_paths():
    robot = robot_path()
    assert robot.domain == (-5.3, 0.0)
    np.testing.assert_allclose(robot(0.0), [-np.pi / 3, 5 * np.cos(0.6 * np.pi / 3)])
    np.testing.assert_allclose(robot(-5.3)[1], -3.929, atol=1e-3)  # docs/thesis_examples.md "Robot"
    ship = ship_path()
    theta = np.linspace(*ship.domain, 11)
    np.testing.assert_allclose(ship(theta)[:, 1], -1e3 * np.sin(-1.5e-3 * theta), atol=1e-9)
    assert (ship.domain[1] - ship.domain[0]) * 1.5e-3 / (2 * np.pi) > 4  # several periods


def test_van_de_vusse_paths_meet():
    p1, p2 = vdv_path_p1(), vdv_path_p2()
    assert p1.domain == (2.2, 2.69) and p2.domain == (110.0, 114.21)
    np.testing.assert_allclose(p1(2.5), [110.0, 2.5])
    np.testing.assert_allclose(p2(110.0)[1], 2.696, atol=5e-4)
    assert np.abs(p2(110.0) - p1(2.69)).max() < 0.01  # erratum: E1 = 9758.3 K
    assert vdv_path_p2(E1=9578.3)(110.0)[1] == pytest.approx(2.459, abs=1e-3)  # as printed
    k1 = 1.287e12 * np.exp(-9758.3 / 387.15)
    k2 = 9.043e9 * np.exp(-8560.0 / 387.15)
    assert p2(114.0)[1] == pytest.approx(2 * np.sqrt((k1 + 5.1 * k2) / k1), rel=1e-14)
