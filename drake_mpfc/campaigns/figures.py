"""A campaign's outcomes and figures (drawn by `drake_mpfc.viz.campaign`).

Each run's outcome (`outcomes`):

- ``reached``: no failed solve, the path's end reached (``path_end_time``) and the final
  path error within ``tolerance`` (converged and reached the path's end),
- ``recovered``: the same after failed solves (the controller fell back on some samples,
  e.g. least-violation plans while the terminal set is out of reach from a far start),
- ``slow``: no failed solve, but the path's end not reached within the run's duration
  and the final path error: a loop that converges slowly (E2 near the end), or one that
  applies unconverged plans without moving (the car at rest facing backwards, every
  sample at its iteration limit),
- ``failed solves``: at least one sample whose solve failed (``solver.failures``, the
  controller fell back), and the path's end not reached within ``tolerance``,
- ``error``: the run raised, timed out, stopped on a non-finite state or lost its worker.

For a robot_mpfc campaign over ``x0[0]`` and ``x0[1]`` (q1(0), q2(0)) the outcome map is
Fig. 5.8's region of initial conditions, with the path p(θ) (5.23) in the joint plane.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .store import columns, read_results

OUTCOMES = ("reached", "recovered", "slow", "failed solves", "error")
LABELS = ("converged, reached the path's end", "reached the path's end after failed solves",
          "the end not reached, no failed solve", "failed solves", "error")


def outcomes(cols: dict, tolerance: float = 1e-2) -> np.ndarray:
    """The outcome of each run (an index into `OUTCOMES`) from results columns."""
    n = len(cols["run_id"])
    nan = np.full(n, np.nan)
    error = cols["status"] != "ok"
    failures = cols.get("solver.failures", nan)
    failed = ~error & (np.nan_to_num(failures) > 0)
    end = cols.get("path_end_time", nan)
    final = cols.get("final_path_error", nan)
    at_end = ~error & np.isfinite(end) & (np.nan_to_num(final, nan=np.inf) <= tolerance)
    out = np.full(n, OUTCOMES.index("slow"))
    out[at_end & ~failed] = OUTCOMES.index("reached")
    out[at_end & failed] = OUTCOMES.index("recovered")
    out[~at_end & failed] = OUTCOMES.index("failed solves")
    out[error] = OUTCOMES.index("error")
    return out


def _swept_numbers(cols: dict, labels) -> list[str]:
    return [k for k in labels if k in cols and cols[k].dtype == float]


def _robot_path_joints():
    from drake_mpfc.thesis.robot import robot_path

    path = robot_path()
    return path(np.linspace(*path.domain, 400))


def draw_campaign(folder, scenario: str | None = None, out_dir=None,
                  tolerance: float = 1e-2) -> list[Path]:
    """The figures of the campaign in ``folder`` (written into ``out_dir``, default the
    folder): for the first two numeric swept columns the outcome map
    (``campaign_outcomes``) and the path-end-time map (``campaign_path_end_time``);
    histograms of the runs' median solve times and final path errors
    (``campaign_histograms``). A robot_mpfc campaign over x0[0], x0[1] draws the outcome
    map as ``robot_fig_5_8_region`` with the path. Returns the paths written."""
    import json

    folder = Path(folder)
    out_dir = folder if out_dir is None else Path(out_dir)
    spec_path = folder / "campaign.json"
    spec = json.loads(spec_path.read_text()) if spec_path.exists() else {}
    scenario = scenario or spec.get("scenario", "")
    labels = [a["label"] for a in spec.get("grid", []) + spec.get("random", [])]
    table = read_results(folder)
    if not table.num_rows:
        raise ValueError(f"{folder} holds no campaign rows (no results.parquet)")
    cols = columns(table)
    from drake_mpfc.viz import campaign as draw

    written = []
    swept = _swept_numbers(cols, labels)
    code = outcomes(cols, tolerance)
    if len(swept) >= 2:
        xk, yk = swept[:2]
        robot = scenario == "robot_mpfc" and (xk, yk) == ("x0[0]", "x0[1]")
        curve = _robot_path_joints() if robot else None
        written.append(draw.outcome_map(
            cols[xk], cols[yk], code, LABELS, "q1(0) [rad]" if robot else xk,
            "q2(0) [rad]" if robot else yk, out_dir,
            "robot_fig_5_8_region" if robot else "campaign_outcomes",
            title=("Fig. 5.8: region of initial conditions" if robot
                   else f"{scenario}: outcome of each run"),
            curve=curve, curve_label="path p(θ)"))
        nan = np.full(len(code), np.nan)
        written.append(draw.value_map(cols[xk], cols[yk], cols.get("path_end_time", nan), xk,
                                      yk, "path end time", out_dir, "campaign_path_end_time",
                                      title=f"{scenario}: time to the path's end"))
    nan = np.full(len(code), np.nan)
    written.append(draw.histograms(
        [(cols.get("solver.solve_ms_median", nan), "median solve time per run [ms]", False),
         (cols.get("final_path_error", nan), "final path error", True)],
        out_dir, "campaign_histograms", title=f"{scenario}: {len(code)} runs"))
    return written
