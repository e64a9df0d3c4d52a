"""The one error of identification: settings, data or logs it cannot use."""

from __future__ import annotations


class IdentifyError(ValueError):
    """Identification settings, data or logs that cannot be used; the message names the cause."""
