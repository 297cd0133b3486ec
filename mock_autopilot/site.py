"""The construction site of a mock fleet: the work site's :class:`~skymason.worksite.site.Site`.

The site's state (slots, stock, pick pads, placed and dropped bricks) lives in
:mod:`skymason.worksite.site`, shared with the site process; it is re-exported here, where the
mock's users have always found it. All vehicles of one fleet hold the *same* ``Site`` object,
so a brick placed by UAV 2 is seen by UAV 3 at once (through the TUNNEL site-state broadcast,
see :mod:`skymason.vehicles.site_protocol`).
"""

from __future__ import annotations

from skymason.worksite.site import MAX_PADS, MAX_SLOTS, Placement, Site, SiteSlot, site_from_structure

__all__ = ["SiteSlot", "Site", "Placement", "site_from_structure", "MAX_SLOTS", "MAX_PADS"]
