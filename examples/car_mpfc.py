"""State-space MPFC of the kinematic car (Section 5.1.4), played back in MeshCat.

The car (5.13) follows the path (5.14) with the timing law θ' = -λθ + v, the
zero-path terminal constraint and the end penalty E1(θ) = -1900 θ. After the
simulation the run is drawn in MeshCat (path, trace, the car and the reference
p(θ(t))) as an animation: open the URL Drake prints.

    python examples/car_mpfc.py --duration 20
    python examples/car_mpfc.py --duration 5 --no-meshcat
"""

import argparse
import json
import sys

from pydrake.geometry import StartMeshcat

from drake_mpfc.scenarios import car_mpfc
from drake_mpfc.thesis.car import car_path
from drake_mpfc.viz.meshcat import publish_car_run


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    parser.add_argument("--no-meshcat", action="store_true", help="do not start MeshCat")
    args = parser.parse_args(argv)

    config = car_mpfc.Config(duration=args.duration)  # the thesis's settings, E1
    result = car_mpfc.run(config)  # car, timing law, MPFC, loggers, simulated
    logs, metrics = result.logs, result.metrics
    print(json.dumps(metrics, indent=2))
    if not args.no_meshcat:
        meshcat = StartMeshcat()
        publish_car_run(meshcat, car_path(), logs)
        if sys.stdin.isatty():
            input(f"Replay the run at {meshcat.web_url()}; press Enter to quit. ")
    return metrics


if __name__ == "__main__":
    main()
