"""The public face: `import drake_mpfc as dm` and the subpackages' re-exports."""

import importlib

import pytest

import drake_mpfc as dm

SUBPACKAGES = ["drake_mpfc.ocp", "drake_mpfc.problems", "drake_mpfc.controllers",
               "drake_mpfc.plants", "drake_mpfc.design", "drake_mpfc.viz",
               "drake_mpfc.scenarios", "drake_mpfc.campaigns"] + [
                   f"drake_mpfc.thesis.{name}" for name in (
                       "car", "cstr", "double_integrator", "robot", "ship", "van_de_vusse")]


def test_the_names_a_diagram_script_needs():
    for name in ("MPFC", "MPFCProblem", "SplinePath", "FunctionPath", "Box",
                 "FirstOrderTimingLaw", "IntegratorChainTimingLaw", "TimingLawSystem",
                 "SymbolicPlantModel"):
        assert name in dm.__all__ and name in dir(dm)
        assert getattr(dm, name).__name__ == name


def test_every_top_level_name_is_its_home_module_object():
    for name in dm.__all__:
        value = getattr(dm, name)
        home = importlib.import_module(value.__module__)
        assert getattr(home, name) is value


@pytest.mark.parametrize("package", SUBPACKAGES)
def test_subpackages_export_what_they_list(package):
    module = importlib.import_module(package)
    assert len(set(module.__all__)) == len(module.__all__)
    for name in module.__all__:
        assert getattr(module, name) is not None


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'MPCF'"):
        dm.MPCF  # noqa: B018
