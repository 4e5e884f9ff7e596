"""``--set FIELD=JSON``: the command line's name of `drake_mpfc.scenarios.overrides`.

The converter lives with the scenarios' Configs, so a campaign (`drake_mpfc.campaigns`)
applies a grid point's assignments exactly as ``run`` applies ``--set``.
"""

from drake_mpfc.scenarios.overrides import apply_overrides

__all__ = ["apply_overrides"]
