"""Section 4.3.2: the full ship under the feedforward u_P stays on the path."""

import numpy as np

from drake_mpfc.scenarios import ship_followability as sf


def test_feedforward_keeps_the_ship_on_the_path(tmp_path, documented_metrics):
    result = sf.run(sf.Config(duration=600.0, samples=1201), out_dir=tmp_path)
    m = result.metrics
    documented_metrics(sf, m)
    # u_P is applied open loop as a spline through its samples: the error stays small
    assert m["max_path_error"] < 1e-2  # measured 2.6e-3 over 600 s (open loop)
    assert m["min_delta"] > 0  # forward motion, away from the singular set δ = 0
    assert m["max_abs_u_P"] <= 0.85  # within the rudder bound of 5.2.3
    assert np.all(np.diff(result.logs["eta"][:, 0]) > 0)
    assert {p.name for p in result.figures} == {"ship_fig_4_3.png", "ship_fig_4_4.png"}
