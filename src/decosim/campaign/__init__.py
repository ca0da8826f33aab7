"""Fault campaigns: many runs of one base system over axes, on Dask distributed.

- :mod:`~decosim.campaign.spec`: the campaign file schema (pydantic v2) and
  :func:`load_campaign`;
- :mod:`~decosim.campaign.expand`: :func:`expand` a campaign into checked runs
  (one system table each, deterministic run ids);
- :mod:`~decosim.campaign.runner`: :func:`run_campaign` on a local cluster or a
  running scheduler, resumable;
- :mod:`~decosim.campaign.index`: the ``index.parquet`` of a campaign;
- :mod:`~decosim.campaign.report`: :func:`campaign_report` (summary tables, figures);
- :mod:`~decosim.campaign.cli`: the ``campaign`` / ``campaign-report`` subcommands.
"""

from __future__ import annotations

from decosim.campaign.expand import Expansion, RunPlan, expand
from decosim.campaign.spec import CampaignSpec, load_campaign, parse_campaign

__all__ = [
    "CampaignSpec",
    "Expansion",
    "RunPlan",
    "campaign_report",
    "expand",
    "load_campaign",
    "parse_campaign",
    "run_campaign",
]


def __getattr__(name: str):  # the runner imports pandas and dask; load it on first use
    if name == "run_campaign":
        from decosim.campaign.runner import run_campaign

        return run_campaign
    if name == "campaign_report":
        from decosim.campaign.report import campaign_report

        return campaign_report
    raise AttributeError(f"module 'decosim.campaign' has no attribute {name!r}")
