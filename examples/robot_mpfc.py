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

from drake_mpfc.scenarios import robot_mpfc


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=4.0, help="simulated time [s]")
    parser.add_argument("--no-meshcat", action="store_true", help="do not start MeshCat")
    args = parser.parse_args(argv)

    config = robot_mpfc.Config(duration=args.duration)  # the thesis's settings
    meshcat = None if args.no_meshcat else StartMeshcat()
    # MultibodyPlant + SceneGraph, timing law, MPFC, loggers (+ MeshcatVisualizer),
    # simulated from config.x0; the recording is published in MeshCat at the end.
    result = robot_mpfc.run(config, meshcat=meshcat)
    print(json.dumps(result.metrics, indent=2))
    if meshcat is not None and sys.stdin.isatty():
        input(f"Replay the run at {meshcat.web_url()}; press Enter to quit. ")
    return result.metrics


if __name__ == "__main__":
    main()
