"""The common base of the problems: the `Discretisation` and the check of the plant model.

Every problem (`MPFCProblem`, `TrackingProblem`, `SetPointProblem`) linearises its plant
with the model's own Jacobians; a hand-written model is compared with finite
differences of its f and h when the problem is built (`check_jacobians`), unless
``check_model=False``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np  # noqa: F401  (the inherited fields' annotations name np)

from drake_mpfc.ocp.discretisation import Discretisation
from drake_mpfc.plants.checks import check_jacobians


@dataclass(kw_only=True)
class PlantProblem(Discretisation):
    """A `Discretisation` with a plant model to check (keyword-only fields).

    Attributes:
        check_model: compare the plant's ``jacobians`` and ``output_jacobian`` with
            central differences of f and h at a few points inside its bounds when the
            problem is built (`check_jacobians`); a wrong entry is refused with a
            ValueError naming it. False skips the check (models with generated
            derivatives, `SymbolicPlantModel`, are never checked).
    """

    check_model: bool = True

    def check_plant(self, model) -> None:
        """The check of ``model``, the problem's plant, where ``check_model`` is on."""
        if self.check_model:
            check_jacobians(model)
