"""TOML text to a dict: every way the parser can fail is a `ConfigError` naming the line and key.

tomllib raises more than `TOMLDecodeError`: a `RecursionError` for arrays nested a few hundred
deep and a plain `ValueError` for an integer past Python's digit limit
(`sys.get_int_max_str_digits`). Either would end `smactl run` with a traceback; here each is a
problem of the file like any other, keyed by the dotted key of the line it is on.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path
from typing import Any

from smactl.config.problems import MISSING, ConfigError, Problem

#: The key a TOML line sets (`key = ...`, dotted or quoted).
_LINE_KEY = re.compile(r"""^\s*([A-Za-z0-9_.\-"' ]+?)\s*=""")
#: A table header, `[name]` or `[[name]]` (group 1: the second bracket of an array's).
_HEADER = re.compile(r"^\s*\[(\[?)([^\[\]]+)\]")


def parse_toml(text: str, path: Path) -> dict[str, Any]:
    """The TOML `text` of the file `path` as a dict, or `ConfigError` naming the line and key
    (see the module doc)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError([Problem("<file>", str(path), f"invalid TOML: {err}")], path) from err
    except RecursionError as err:
        line = _deepest_line(text)
        reason = "invalid TOML: arrays or inline tables nested too deeply"
        raise ConfigError([_line_problem(text, line, path, reason)], path) from err
    except ValueError as err:  # an integer past Python's digit limit
        limit = sys.get_int_max_str_digits()
        match = re.search(rf"[0-9_]{{{limit + 1},}}", text)
        line = text.count("\n", 0, match.start()) if match else 0
        digits = f"{len(match.group())} digits" if match else str(err)
        reason = f"invalid TOML: an integer of {digits} (at most {limit})"
        raise ConfigError([_line_problem(text, line, path, reason)], path) from err


def _deepest_line(text: str) -> int:
    """The (0-based) line where bracket nesting first gets deepest (strings not told apart:
    only used to point at the line of an error)."""
    depth = best = where = 0
    for i, line in enumerate(text.splitlines()):
        for ch in line:
            depth += (ch in "[{") - (ch in "]}")
            if depth > best:
                best, where = depth, i
    return where


def _line_problem(text: str, line: int, path: Path, reason: str) -> Problem:
    """A problem at `line` (0-based) of the file, keyed by the dotted key the line sets
    (`daemon.log_queue`, `actuator[1].u_max_a`) if it sets one, else `<file>`."""
    lines = text.splitlines()
    match = _LINE_KEY.match(lines[line]) if line < len(lines) else None
    if match is None:
        return Problem("<file>", MISSING, f"{reason} (line {line + 1} of {path})")
    return Problem(
        _table_at(lines[:line]) + match.group(1).strip(),
        MISSING,
        f"{reason} (line {line + 1} of {path})",
    )


def _table_at(lines: list[str]) -> str:
    """The prefix of keys after `lines`: `""` at the top, `daemon.` in `[daemon]`,
    `actuator[1].` in the second `[[actuator]]`."""
    prefix = ""
    arrays: dict[str, int] = {}
    for line in lines:
        header = _HEADER.match(line)
        if header is None:
            continue
        name = header.group(2).strip()
        if header.group(1):
            arrays[name] = arrays.get(name, -1) + 1
            prefix = f"{name}[{arrays[name]}]."
        else:
            prefix = f"{name}."
    return prefix
