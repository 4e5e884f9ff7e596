"""The ``--set FIELD=JSON`` converter of the command line (`drake_mpfc.cli.overrides`)."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import pytest

from drake_mpfc.cli.overrides import apply_overrides


class Penalty(enum.Enum):
    LINEAR = "E1"
    QUADRATIC = "E2"


@dataclass(frozen=True)
class Weights:
    q: float = 1.0
    r: float = 2.0

    def __post_init__(self):
        if self.q <= 0:
            raise ValueError(f"q must be positive, got {self.q}")


@dataclass(frozen=True)
class Config:
    horizon: float = 1.0
    nodes: int = 20
    meshcat: bool = False
    name: str = "car"
    x0: np.ndarray = field(default_factory=lambda: np.array([-30.0, 1.0, 0.0]))
    q_diag: tuple[float, ...] = (1e4, 1e5, 1e4)
    v_bounds: tuple[float, float] = (0.0, 6.0)
    penalty: Penalty = Penalty.LINEAR
    weights: Weights = field(default_factory=Weights)
    seed: int | None = None

    def __post_init__(self):
        if self.horizon <= 0:
            raise ValueError(f"horizon must be positive, got {self.horizon}")
        if self.v_bounds[0] > self.v_bounds[1]:
            raise ValueError("v_bounds inverted")
        object.__setattr__(self, "x0", np.asarray(self.x0, dtype=float))


@dataclass
class PlainConfig:
    gain = 1.0  # not a field (no annotation)
    steps: int = 3
    scale: float = 1.5


def test_overrides_of_scalar_fields():
    config = apply_overrides(Config(), ["horizon=2.5", "nodes=30", "meshcat=true",
                                        'name="ship"'])
    assert config.horizon == 2.5 and isinstance(config.horizon, float)
    assert config.nodes == 30 and isinstance(config.nodes, int)
    assert config.meshcat is True
    assert config.name == "ship"
    # Integers are fine for floats, integral floats for ints, a bare word for str.
    config = apply_overrides(Config(), ["horizon=3", "nodes=40.0", "name=robot"])
    assert config.horizon == 3.0 and isinstance(config.horizon, float)
    assert config.nodes == 40 and isinstance(config.nodes, int)
    assert config.name == "robot"
    # The original is untouched and an empty list is the identity.
    assert Config().horizon == 1.0
    base = Config()
    assert apply_overrides(base, []) is base


def test_overrides_of_arrays_tuples_and_optionals():
    config = apply_overrides(Config(), ["x0=[-20, 0.5, 0.1]", "q_diag=[1, 2]",
                                        "v_bounds=[1, 5]", "seed=7"])
    assert isinstance(config.x0, np.ndarray)
    np.testing.assert_array_equal(config.x0, [-20.0, 0.5, 0.1])
    assert config.q_diag == (1.0, 2.0) and all(isinstance(q, float) for q in config.q_diag)
    assert config.v_bounds == (1.0, 5.0)
    assert config.seed == 7
    assert apply_overrides(config, ["seed=null"]).seed is None


def test_overrides_of_enum_fields_by_name_or_value():
    assert apply_overrides(Config(), ["penalty=QUADRATIC"]).penalty is Penalty.QUADRATIC
    assert apply_overrides(Config(), ['penalty="E2"']).penalty is Penalty.QUADRATIC
    assert apply_overrides(Config(), ["penalty=quadratic"]).penalty is Penalty.QUADRATIC
    with pytest.raises(ValueError, match=r"penalty.*one of: LINEAR, QUADRATIC"):
        apply_overrides(Config(), ["penalty=CUBIC"])


def test_overrides_of_nested_dataclass_fields():
    config = apply_overrides(Config(), ["weights.q=5", "weights.r=0.5"])
    assert config.weights == Weights(q=5.0, r=0.5)
    config = apply_overrides(Config(), ['weights={"r": 3}'])
    assert config.weights == Weights(q=1.0, r=3.0)
    with pytest.raises(ValueError, match=r"unknown field 'weights.s'.*valid fields: q, r"):
        apply_overrides(Config(), ["weights.s=1"])
    with pytest.raises(ValueError, match="q must be positive"):
        apply_overrides(Config(), ["weights.q=-1"])
    with pytest.raises(ValueError, match="no members"):
        apply_overrides(Config(), ["horizon.x=1"])


def test_plain_dataclass_is_supported():
    config = apply_overrides(PlainConfig(), ["steps=5", "scale=2"])
    assert (config.steps, config.scale) == (5, 2.0)
    with pytest.raises(ValueError, match="unknown field 'gain'"):
        apply_overrides(PlainConfig(), ["gain=2"])


def test_unknown_field_is_refused_with_the_valid_fields():
    with pytest.raises(ValueError) as info:
        apply_overrides(Config(), ["horizn=2"])
    message = str(info.value)
    assert "horizn" in message
    assert "valid fields: horizon, nodes, meshcat, name, x0" in message


@pytest.mark.parametrize("assignment, expected", [
    ("horizon=fast", r"horizon.*not valid JSON.*float"),
    ("horizon=[1, 2", r"horizon.*not valid JSON"),
    ("horizon=true", r"horizon: expected float"),
    ('horizon="2"', r"horizon: expected float"),
    ("nodes=2.5", r"nodes: expected int"),
    ("meshcat=1", r"meshcat: expected bool"),
    ("name=3", r"name: expected str"),
    ("x0=[[1, 2, 3]]", r"x0: expected array"),
    ('x0=["a", "b"]', r"x0: expected array"),
    ("v_bounds=[1, 2, 3]", r"v_bounds: expected tuple\[float, float\]"),
    ("q_diag=3", r"q_diag: expected tuple"),
    ("seed=1.5", r"seed: expected int \| None"),
])
def test_bad_values_are_refused_naming_field_and_type(assignment, expected):
    with pytest.raises(ValueError, match=expected):
        apply_overrides(Config(), [assignment])


@pytest.mark.parametrize("assignment", ["horizon", "=2", "  =2"])
def test_malformed_assignments_are_refused(assignment):
    with pytest.raises(ValueError, match="FIELD=JSON"):
        apply_overrides(Config(), [assignment])


def test_post_init_validation_runs_on_the_result():
    with pytest.raises(ValueError, match=r"horizon.*invalid Config.*horizon must be positive"):
        apply_overrides(Config(), ["horizon=-1"])
    with pytest.raises(ValueError, match="v_bounds inverted"):
        apply_overrides(Config(), ["v_bounds=[6, 0]"])
    # All assignments are validated together, so intermediate states do not matter.
    config = apply_overrides(Config(), ["v_bounds=[7, 8]"])
    assert config.v_bounds == (7.0, 8.0)


def test_overrides_refuse_non_dataclasses_and_a_single_string():
    with pytest.raises(TypeError):
        apply_overrides({"horizon": 1.0}, ["horizon=2"])
    with pytest.raises(TypeError):
        apply_overrides(Config(), "horizon=2")
