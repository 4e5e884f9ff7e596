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


@pytest.fixture
def documented_metrics(tmp_path):
    """Check a scenario run's metrics.json against the scenario's `METRICS` registry:
    every key written is documented, every documented key (but the optional ones) is
    written."""
    from drake_mpfc.scenarios.base import read_metrics, undocumented_metrics, write_metrics

    def check(module, metrics):
        written = read_metrics(write_metrics(metrics, tmp_path / "metrics").parent)
        extra, missing = undocumented_metrics(written, module.METRICS,
                                              getattr(module, "OPTIONAL_METRICS", ()))
        assert extra == [], f"{module.__name__}: keys written but not in METRICS"
        assert missing == [], f"{module.__name__}: keys in METRICS not written"

    return check
