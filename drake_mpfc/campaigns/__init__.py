"""Campaigns: many closed loops of a scenario over a grid or a random sample, on Dask.

`Campaign` describes the runs (checked before anything runs) and `Campaign.run` runs them
on a Dask `LocalCluster` or an existing cluster (``scheduler="tcp://host:port"``), writing
one row per run into ``DIR/results.parquet`` as runs finish; `read_results` reads it,
`draw_campaign` draws the outcome and path-end-time maps and the histograms. The command
line is ``python -m drake_mpfc sweep`` (`drake_mpfc.cli`). Needs the extra
``drake_mpfc[campaigns]`` (dask[distributed], pyarrow).
"""

from .campaign import DEFAULT_TIMEOUT, Campaign, CampaignError, CampaignSummary
from .figures import OUTCOMES, draw_campaign, outcomes
from .grid import Axis, parse_axis
from .store import columns, is_timing_column, read_results

__all__ = ["Axis", "Campaign", "CampaignError", "CampaignSummary", "DEFAULT_TIMEOUT",
           "OUTCOMES", "columns", "draw_campaign", "is_timing_column", "outcomes",
           "parse_axis", "read_results"]
