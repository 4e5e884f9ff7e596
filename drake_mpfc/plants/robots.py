"""Robot descriptions from the ``example-robot-data`` package (the optional extra ``robots``).

The PyPI package ``example-robot-data`` installs its URDFs and meshes under its cmeel
prefix, ``share/example-robot-data``; the URDFs name their meshes
``package://example-robot-data/...``. `ConfigureExampleRobotData` maps that package for a
Drake `Parser`; `ur5_plant` parses the Universal Robots UR5 into a finalised plant.
"""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

__all__ = ["EXAMPLE_ROBOT_DATA", "UR5_URL", "AddUR5", "ConfigureExampleRobotData",
           "example_robot_data_dir", "ur5_plant"]

EXAMPLE_ROBOT_DATA = "example-robot-data"
"""The package name the URDFs' ``package://`` URLs use."""

UR5_URL = "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
"""The UR5 (6 revolute joints, effort limits 150/150/150/28/28/28 N m); frame ``tool0``
is the flange."""


def example_robot_data_dir() -> Path:
    """The directory holding ``robots/`` of the installed ``example-robot-data``, or a
    ModuleNotFoundError saying how to install it."""
    try:
        dist = metadata.distribution(EXAMPLE_ROBOT_DATA)
    except metadata.PackageNotFoundError:
        raise ModuleNotFoundError(
            "the robot descriptions need the package example-robot-data: "
            "pip install 'drake_mpfc[robots]'") from None
    directory = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    if not (directory / "robots").is_dir():
        raise FileNotFoundError(f"example-robot-data is installed, but {directory}/robots "
                                "is missing")
    return directory


def ConfigureExampleRobotData(parser: Parser) -> Parser:
    """Map the package ``example-robot-data`` for ``parser``; returns ``parser``."""
    package_map = parser.package_map()
    if not package_map.Contains(EXAMPLE_ROBOT_DATA):
        package_map.Add(EXAMPLE_ROBOT_DATA, str(example_robot_data_dir()))
    return parser


def ur5_plant(time_step: float = 0.0) -> MultibodyPlant:
    """The UR5 parsed from `UR5_URL` into a finalised plant (continuous by default), its base
    welded to the world at the origin (the URDF's ``world_joint``)."""
    plant = MultibodyPlant(time_step)
    ConfigureExampleRobotData(Parser(plant)).AddModelsFromUrl(UR5_URL)
    plant.Finalize()
    return plant


def AddUR5(plant: MultibodyPlant, collision: bool = False):
    """Parse the UR5 into ``plant`` (not finalised; e.g. one registered with a SceneGraph)
    and return its model instance. Its visual meshes are COLLADA files; its collision
    meshes are STL files, which Drake's SceneGraph does not take as convex hulls, so
    ``collision=False`` (the default) drops the collision elements (the dynamics do not
    use them)."""
    parser = ConfigureExampleRobotData(Parser(plant))
    if collision:
        (instance,) = parser.AddModelsFromUrl(UR5_URL)
        return instance
    path = example_robot_data_dir() / UR5_URL.split("/", 3)[3]
    text = re.sub(r"<collision\b.*?</collision>", "", path.read_text(), flags=re.S)
    (instance,) = parser.AddModelsFromString(text, "urdf")
    return instance
