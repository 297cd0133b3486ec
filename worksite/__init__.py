"""worksite: the construction site as its own component, for any autopilot.

- :mod:`skymason.worksite.site`: the site's state (slots, stock, pick pads, placed bricks);
- :mod:`skymason.worksite.model`: the sans-IO model deciding grasps and releases from a
  vehicle's gripper point and its gripper closing or opening (:class:`WorkSite`); the mock
  autopilot's built-in site is this model too;
- :mod:`skymason.worksite.process`: the site process (:class:`SiteProcess`, ``skymason site``),
  which watches each vehicle on a MAVLink link of its own and serves, on its own system id,
  what a site camera would: the site observation and a grasp sensor per UAV.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skymason._lazy import lazy_exports

_EXPORTS = {
    "Site": "worksite.site", "SiteSlot": "worksite.site", "Placement": "worksite.site",
    "site_from_structure": "worksite.site", "SiteError": "worksite.errors",
    "WorkSite": "worksite.model", "GripperOutcome": "worksite.model", "GripperResult": "worksite.model",
    "GripperTolerances": "worksite.model",
    "SiteProcess": "worksite.process", "GripperServo": "worksite.process", "SITE_SYSTEM_ID": "vehicles.site_protocol",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skymason.worksite.errors import SiteError as SiteError
    from skymason.worksite.model import GripperOutcome as GripperOutcome, GripperResult as GripperResult
    from skymason.worksite.model import GripperTolerances as GripperTolerances, WorkSite as WorkSite
    from skymason.worksite.process import GripperServo as GripperServo, SiteProcess as SiteProcess
    from skymason.worksite.site import Placement as Placement, Site as Site, SiteSlot as SiteSlot
    from skymason.worksite.site import site_from_structure as site_from_structure
    from skymason.vehicles.site_protocol import SITE_SYSTEM_ID as SITE_SYSTEM_ID
