"""Package attributes imported on first use (PEP 562), so that importing one light submodule of
a package (`smactl.config.paths`, `smactl.loop.control.client`) does not import the heavy ones
its `__init__` re-exports (pydantic, NumPy): the daemon's CLI clients start in a fraction of a
second because of it. Each such `__init__` also imports the names under `TYPE_CHECKING`, for
the type checkers."""

from __future__ import annotations

import importlib
import importlib.util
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


#: The optional packages smactl imports on first use, and the extra that brings each
#: (pyproject's `[project.optional-dependencies]`; the core install is a headless controller's).
EXTRAS: dict[str, str] = {
    "matplotlib": "plots",
    "markdown_it": "plots",
    "foxglove": "live",
    "scipy": "identify",
    "can": "can",
    "cantools": "can",
    "cv2": "camera",
    "pyarrow": "parquet",
    "h5py": "mat73",
}


def missing_extra(err: ImportError) -> str | None:
    """For an import that failed because an optional package is not installed, what to do
    (`matplotlib is not installed: pip install 'smactl[plots]'`); None for any other failure."""
    if not isinstance(err, ModuleNotFoundError) or not err.name:
        return None
    root = err.name.partition(".")[0]
    extra = EXTRAS.get(root)
    if extra is None:
        return None
    return f"{root} is not installed: pip install 'smactl[{extra}]'"


def require(*modules: str) -> None:
    """Raises `ModuleNotFoundError` (for `missing_extra`) for the first of `modules` that is not
    installed, without importing any: a command checks what it will need before it spends
    minutes on the part that does not need it."""
    for name in modules:
        if importlib.util.find_spec(name) is None:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
