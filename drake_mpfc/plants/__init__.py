"""Plant models (f, exact Jacobians, h, bounds) and their Drake systems, one file per plant."""

from .base import PlantModel, PlantSystem, selection_output, selection_output_jacobian
from .car import Car, CarModel, CarParameters
from .checks import check_jacobians
from .cstr import Cstr, CstrModel, CstrParameters
from .disturbance import AugmentedDisturbanceModel, InputDisturbanceModel
from .multibody import MultibodyPlantModel
from .ship import Ship, ShipModel, ShipParameters
from .symbolic import SymbolicPlantModel
from .two_link_arm import (
    AddTwoLinkArm,
    ConfigureParser,
    TwoLinkArmHandles,
    TwoLinkArmModel,
    TwoLinkArmParams,
    TwoLinkArmToolModel,
)
from .van_de_vusse import VanDeVusse, VanDeVusseModel, VanDeVusseParameters

__all__ = [
    "AddTwoLinkArm", "AugmentedDisturbanceModel", "Car", "CarModel", "CarParameters",
    "ConfigureParser", "Cstr", "CstrModel", "CstrParameters", "InputDisturbanceModel",
    "MultibodyPlantModel", "PlantModel", "PlantSystem",
    "Ship", "ShipModel",
    "ShipParameters", "SymbolicPlantModel", "TwoLinkArmHandles", "TwoLinkArmModel",
    "TwoLinkArmParams", "TwoLinkArmToolModel", "VanDeVusse", "VanDeVusseModel",
    "VanDeVusseParameters", "check_jacobians", "selection_output",
    "selection_output_jacobian",
]
