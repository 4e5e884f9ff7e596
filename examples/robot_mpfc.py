"""Output MPFC of the 2-DoF robot (Section 5.2.2), played back in MeshCat.

The robot is a `MultibodyPlant` parsed from models/two_link_arm.urdf; the MPFC
follows the joint-space path (5.23) with the timing law θ'' = v and the terminal
region (5.25). The controller is slower than real time, so the run is recorded and
the recording published when the simulation ends: open the URL Drake prints and
replay it from the Animation controls.

    python examples/robot_mpfc.py --duration 1.0
    python examples/robot_mpfc.py --duration 4.0 --no-meshcat
"""

import argparse
import json
import sys

from pydrake.geometry import StartMeshcat
from pydrake.systems.analysis import Simulator

from drake_mpfc.scenarios import robot_mpfc
from drake_mpfc.scenarios.path_following import collect_logs, path_following_metrics


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=4.0, help="simulated time [s]")
    parser.add_argument("--no-meshcat", action="store_true", help="do not start MeshCat")
    args = parser.parse_args(argv)

    config = robot_mpfc.Config(duration=args.duration)  # the thesis's settings
    meshcat = None if args.no_meshcat else StartMeshcat()
    # MultibodyPlant + SceneGraph, timing law, MPFC, loggers (+ MeshcatVisualizer).
    h = robot_mpfc.build(config, meshcat)

    simulator = Simulator(h.diagram)
    context = simulator.get_context()
    h.plant.SetPositionsAndVelocities(h.plant.GetMyMutableContextFromRoot(context), config.x0)
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    if h.visualizer is not None:
        h.visualizer.StartRecording()
    simulator.AdvanceTo(config.duration)

    logs = collect_logs(h.loop, context)
    metrics = path_following_metrics("robot_mpfc", h.loop.controller, logs)
    print(json.dumps(metrics, indent=2))
    if h.visualizer is not None:
        h.visualizer.PublishRecording()
        if sys.stdin.isatty():
            input(f"Replay the run at {meshcat.web_url()}; press Enter to quit. ")
    return metrics


if __name__ == "__main__":
    main()
