"""Domain exceptions of the mock autopilot.

Every error the mock raises on purpose derives from :class:`MockAutopilotError`; its message
names the offending input and what would be accepted, so the CLI can print it alone.
"""

from __future__ import annotations

__all__ = ["MockAutopilotError", "ConfigError", "FaultSpecError", "SiteError", "SiteProtocolError"]


class MockAutopilotError(Exception):
    """Base class of the mock autopilot's own errors."""


class ConfigError(MockAutopilotError, ValueError):
    """A vehicle, fleet or command-line setting is out of range or inconsistent."""


class FaultSpecError(ConfigError):
    """A fault specification such as ``--crash 2@30`` or ``--outage 1@10:5`` is malformed."""


from skymason.vehicles.site_protocol import SiteProtocolError  # noqa: E402  (the protocol's own error, re-exported)
from skymason.worksite.errors import SiteError  # noqa: E402  (the work site's own error, re-exported: a site is inconsistent)
