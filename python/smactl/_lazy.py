"""Package attributes imported on first use (PEP 562), so that importing one light submodule of
a package (`smactl.config.paths`, `smactl.loop.control.client`) does not import the heavy ones
its `__init__` re-exports (pydantic, NumPy): the daemon's CLI clients start in a fraction of a
second because of it. Each such `__init__` also imports the names under `TYPE_CHECKING`, for
the type checkers."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def exports(
    package: str, modules: Mapping[str, Sequence[str]]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """`(__getattr__, __dir__)` for `package`, whose names are `modules[submodule]`: each
    imported from `package.submodule` when first asked for, then kept in the package."""
    where = {name: sub for sub, names in modules.items() for name in names}

    def getattr_(name: str) -> Any:
        sub = where.get(name)
        if sub is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{sub}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def dir_() -> list[str]:
        return sorted({*vars(sys.modules[package]), *where})

    return getattr_, dir_
