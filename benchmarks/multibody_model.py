"""`MultibodyPlantModel` against hand-written and AutoDiffXd linearisations.

The construction time and the time of one ``linearize(x, u)`` (f, ∂f/∂x, ∂f/∂u) on N
random nodes (leading shape (N,)): the thesis's 2-DoF arm from its URDF against the
hand-written `TwoLinkArmToolModel` and the `SymbolicPlantModel` of arm_cartesian, and, if
example-robot-data is installed (extra ``robots``), the 6-DoF UR5 against a loop of
AutoDiffXd ``EvalTimeDerivatives`` over the nodes, with the UR5 model's parts (M and τ
from the plant, the forward-mode program of ∂ID/∂x, f alone, the output rate). Medians
over the repetitions. Prints; writes nothing.

    python benchmarks/multibody_model.py [--nodes 30] [--repeats 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from drake_mpfc.plants.multibody import MultibodyPlantModel
from drake_mpfc.plants.two_link_arm import TWO_LINK_ARM_URL, ConfigureParser
from drake_mpfc.scenarios import arm_cartesian


def median_time(fn, repeats: int) -> float:
    fn()  # compiles what is compiled on first use
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def built(make):
    t = time.perf_counter()
    model = make()
    return model, time.perf_counter() - t


def autodiff_linearize(plant):
    ad = plant.ToAutoDiffXd()
    context = ad.CreateDefaultContext()
    port, nx = ad.get_actuation_input_port(), plant.num_multibody_states()

    def linearize(x, u):
        out = []
        for xk, uk in zip(x, u, strict=True):
            w = InitializeAutoDiff(np.concatenate([xk, uk]))[:, 0]
            ad.SetPositionsAndVelocities(context, w[:nx])
            port.FixValue(context, w[nx:])
            out.append(ExtractGradient(ad.EvalTimeDerivatives(context).CopyToVector()))
        return out

    return linearize


def report(name, entries, x, u, repeats):
    print(name)
    for label, model, build in entries:
        fn = model.linearize if hasattr(model, "linearize") else model
        t = median_time(lambda fn=fn: fn(x, u), repeats)
        b = "" if build is None else f", built in {build:.3g} s"
        print(f"  {label:<34} linearize {t * 1e3:8.3f} ms{b}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    n = args.nodes

    plant = MultibodyPlant(0.0)
    ConfigureParser(Parser(plant)).AddModelsFromUrl(TWO_LINK_ARM_URL)
    plant.Finalize()
    mb, t_mb = built(lambda: MultibodyPlantModel(plant, "tool", output_axes=(0, 2)))
    sym, t_sym = built(lambda: arm_cartesian.tool_model(arm_cartesian.PredictionModel.SYMBOLIC))
    hand = arm_cartesian.tool_model(arm_cartesian.PredictionModel.HAND_WRITTEN)
    x = np.c_[rng.uniform(-3, 3, (n, 2)), rng.uniform(-4, 4, (n, 2))]
    u = rng.uniform(-4000, 4000, (n, 2))
    report(f"2-DoF arm, {n} nodes", [
        ("TwoLinkArmToolModel (hand-written)", hand, None),
        ("SymbolicPlantModel", sym, t_sym),
        ("MultibodyPlantModel", mb, t_mb),
        ("AutoDiffXd loop", autodiff_linearize(plant), None)], x, u, args.repeats)

    try:
        from drake_mpfc.plants.robots import ur5_plant
        ur5 = ur5_plant()
    except ModuleNotFoundError as err:
        print(f"UR5 skipped: {err}")
        return
    mb, t_mb = built(lambda: MultibodyPlantModel(ur5, "tool0"))
    x = rng.uniform(-3, 3, (n, 12))
    u = rng.uniform(-20, 20, (n, 6))
    report(f"UR5 (6 DoF), {n} nodes", [
        ("MultibodyPlantModel", mb, t_mb),
        ("AutoDiffXd loop", autodiff_linearize(ur5), None)], x, u, args.repeats)
    print("  of which (see drake_mpfc/plants/multibody.py for the choice):")
    a = mb.f(x, u)[:, 6:]
    for label, fn in (
            ("M(q), τ(q, v) from the plant, per node", lambda: mb._mass_and_bias(x)),
            (f"∂ID/∂x, {len(mb._inverse_dynamics._program)} operations × 12 lanes",
             lambda: mb._inverse_dynamics_jacobian(x, a)),
            ("f alone", lambda: mb.f(x, u)),
            ("output_rate", lambda: mb.output_rate(x, u))):
        print(f"    {label:<44} {median_time(fn, args.repeats) * 1e3:8.3f} ms")
    print("  chosen: M, τ in double by the plant (C++, ~12 µs a node) and only the 6 x 12\n"
          "  Jacobian of the inverse dynamics M(q) a + τ(q, v) at a = v', by forward mode\n"
          "  over x alone, batched by levels; before, M and τ with their 42 x 13 Jacobians\n"
          "  (~2150 operations, one numpy call each, twice for the massless tool0) took\n"
          "  2.4-3x as long (see the module for each step and what was not taken).")

if __name__ == "__main__":
    main()
