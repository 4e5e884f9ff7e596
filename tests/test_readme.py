"""The README's diagram script runs as printed and follows its path."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"
LAST_LINE = "Simulator(builder.Build()).AdvanceTo(5.0)"


def test_readme_diagram_script_runs_and_follows_the_path():
    (code,) = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert code.strip().endswith(LAST_LINE)
    code = code.replace(LAST_LINE, "simulator = Simulator(builder.Build())\n"
                                   "simulator.AdvanceTo(5.0)")
    ns = {}
    exec(compile(code, str(README), "exec"), ns)
    context = ns["simulator"].get_context()
    car, timing, path = ns["car"], ns["timing"], ns["path"]
    x = car.get_state_output_port().Eval(car.GetMyContextFromRoot(context))
    theta = timing.get_z_output_port().Eval(timing.GetMyContextFromRoot(context))[0]
    assert theta > path.domain[0] + 5.0  # moved forward along the path
    assert np.linalg.norm(x - path(min(theta, 0.0))) < 1e-2
