"""Fixtures shared by test modules of different folders."""

import pytest

from drake_mpfc.design.followability import ExactPathFollowingInputs, relative_degree
from drake_mpfc.design.symbolic_systems import augmented_system
from drake_mpfc.plants.ship import ShipModel
from drake_mpfc.thesis.ship import ShipPathFollowing, ship_system


@pytest.fixture(scope="session")
def ship():
    """The ship analysis: closed form (Section 4.3.2) and the general symbolic one."""
    analysis = ShipPathFollowing()
    aug = augmented_system(ship_system(ShipModel()), analysis.path)
    return analysis, aug, relative_degree(aug), ExactPathFollowingInputs(aug)
