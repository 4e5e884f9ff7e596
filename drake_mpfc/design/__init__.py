"""Generic design methods: analysis and offline design for any plant and path.

- `symbolic_systems`: systems (4.1), paths (4.2), the augmented system (4.14).
- `followability`: relative degree, singular points, exact path-following inputs (4.29).
- `trackability`: output trackability (Definition 3.1).
- `zero_dynamics`: zero dynamics in time and their periodic orbits in θ.
- `flat_systems`: flat systems (4.49), the output derivatives (4.53), jet helpers.
- `path_projection`: the projection (4.55)/(4.56) onto the path's chain.
- `consistency`: steady-state consistency (Definition 4.4), input scaling (4.60).
- `minimum_time`: the minimum-time OCP (4.57), its solutions, the chain's exact flow.
- `reference`: references by system inversion (Assumption 3.2).
- `riccati`: the RDE (3.21), K(t) (3.24), V(t, e) (3.25).
- `level_sets`: level sets π(t) of LP (3.39), π~(t) of (3.44).
- `penalties`: end penalties (5.12), (3.45), (3.50), the check (5.12a).
- `path_parameter_region`: the path-parameter feedback (F.3) and E_z (F.4).
- `robot_bounds`: the bounds of Appendix F and the level (F.9).
- `terminal_regions`: the terminal region (5.25)/(F.10) of Appendix F.

Every public name is re-exported here. No module imports a concrete plant or a path of the
thesis; the thesis's instances are in `drake_mpfc.thesis`.
"""

from drake_mpfc.design.consistency import (
    ConsistencyViolation,
    InputScaling,
    PathConsistencyError,
    SteadyStateConsistency,
    input_scaling,
    steady_state_consistency,
)
from drake_mpfc.design.flat_systems import (
    FlatSystem,
    ImplicitEquation,
    jet_value,
    output_derivatives,
    seed_jets,
    taylor_coefficients,
    taylor_compose,
)
from drake_mpfc.design.followability import (
    ExactPathFollowingInputs,
    RelativeDegree,
    SingularDecouplingError,
    SingularPoints,
    augmented_system,
    relative_degree,
    singular_points,
)
from drake_mpfc.design.level_sets import (
    ConstantLevelComparison,
    LevelSetCoefficients,
    LevelSetDesign,
    ShrinkingOptions,
    compare_with_constant_level,
    constructive_level,
    design_level_sets,
    ellipsoid_volume,
    largest_level_below,
    level_set_coefficients,
    solve_level_set_lp,
)
from drake_mpfc.design.minimum_time import (
    FeedforwardSolution,
    MinimumTimeFeedforward,
    chain_flow,
)
from drake_mpfc.design.path_parameter_region import (
    PathParameterRegion,
    path_parameter_gain,
    path_parameter_region,
)
from drake_mpfc.design.path_projection import (
    PathProjection,
    PathValidityError,
    ProjectedMaps,
)
from drake_mpfc.design.penalties import (
    EndPenalty,
    EtaRange,
    LevelSetEndPenalty,
    PathFollowingProfile,
    PathFollowingTrajectory,
    PowerEndPenalty,
    SumOfEndPenalties,
    admissible_eta,
    end_penalty_eta_range,
    path_following_profile,
    path_following_stage_cost,
    path_following_trajectory,
    quadratic_tracking_end_penalty,
)
from drake_mpfc.design.reference import (
    FlatOutputTransition,
    Reference,
    Smoothstep,
)
from drake_mpfc.design.riccati import (
    RiccatiDesign,
    design_riccati,
    riccati_rhs,
    time_grid,
    weight_matrix_Q,
)
from drake_mpfc.design.robot_bounds import (
    RobotBounds,
    check_robot_model,
    level_set_radius,
    robot_bounds,
)
from drake_mpfc.design.symbolic_systems import (
    AugmentedSystem,
    SymbolicPath,
    SymbolicSystem,
    plant_variables,
)
from drake_mpfc.design.terminal_regions import (
    TerminalRegion,
    terminal_region,
    transversal_chain,
    transversal_lqr,
)
from drake_mpfc.design.trackability import (
    TrackabilityReport,
    output_trackable,
)
from drake_mpfc.design.zero_dynamics import (
    periodic_orbit,
    simulate_zero_dynamics,
)

__all__ = [
    "SymbolicSystem",
    "SymbolicPath",
    "AugmentedSystem",
    "augmented_system",
    "plant_variables",
    "RelativeDegree",
    "SingularDecouplingError",
    "SingularPoints",
    "ExactPathFollowingInputs",
    "relative_degree",
    "singular_points",
    "TrackabilityReport",
    "output_trackable",
    "periodic_orbit",
    "simulate_zero_dynamics",
    "ImplicitEquation",
    "FlatSystem",
    "output_derivatives",
    "jet_value",
    "taylor_coefficients",
    "seed_jets",
    "taylor_compose",
    "PathValidityError",
    "PathConsistencyError",
    "ProjectedMaps",
    "PathProjection",
    "ConsistencyViolation",
    "SteadyStateConsistency",
    "steady_state_consistency",
    "InputScaling",
    "input_scaling",
    "chain_flow",
    "FeedforwardSolution",
    "MinimumTimeFeedforward",
    "Smoothstep",
    "FlatOutputTransition",
    "Reference",
    "RiccatiDesign",
    "design_riccati",
    "weight_matrix_Q",
    "riccati_rhs",
    "time_grid",
    "LevelSetCoefficients",
    "ShrinkingOptions",
    "LevelSetDesign",
    "ConstantLevelComparison",
    "level_set_coefficients",
    "solve_level_set_lp",
    "largest_level_below",
    "design_level_sets",
    "constructive_level",
    "ellipsoid_volume",
    "compare_with_constant_level",
    "EndPenalty",
    "PowerEndPenalty",
    "SumOfEndPenalties",
    "EtaRange",
    "admissible_eta",
    "path_following_stage_cost",
    "PathFollowingProfile",
    "path_following_profile",
    "end_penalty_eta_range",
    "PathFollowingTrajectory",
    "path_following_trajectory",
    "LevelSetEndPenalty",
    "quadratic_tracking_end_penalty",
    "path_parameter_gain",
    "PathParameterRegion",
    "path_parameter_region",
    "RobotBounds",
    "robot_bounds",
    "level_set_radius",
    "check_robot_model",
    "transversal_chain",
    "transversal_lqr",
    "TerminalRegion",
    "terminal_region",
]
