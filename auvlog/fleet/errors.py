"""Errors of the fleet layer (catalogue, batches, campaigns, trends)."""

from __future__ import annotations

from auvlog.errors import AuvlogError


class CatalogError(AuvlogError, ValueError):
    """A catalogue file, a log to add or a ``--where`` filter is unusable."""


class CampaignError(AuvlogError, ValueError):
    """A campaign's scenario, controllers or ``--vary`` spec is malformed."""
