"""`ImportDataError`: every refusal of `smactl import`, one message naming the file, the
column or variable, what was expected and what the file holds."""

from __future__ import annotations


class ImportDataError(ValueError):
    """A mapping or a recording that cannot be imported; the message says where and why."""
