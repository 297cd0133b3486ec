"""The work site's own errors."""

from __future__ import annotations

from skymason.planner.errors import SkymasonError

__all__ = ["SiteError"]


class SiteError(SkymasonError, ValueError):
    """A construction site is inconsistent (duplicate brick ids, too many slots, ...) or a site
    setting is out of range (a failure probability outside [0, 1], a tolerance < 0)."""
