"""The one exception class of finray_tracker."""
from __future__ import annotations

__all__ = ["TrackerError"]


class TrackerError(ValueError):
    """Invalid tracker input, configuration or calibration (the message names what and where)."""
