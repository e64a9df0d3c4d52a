"""Shared pytest configuration: hypothesis profiles (a longer one for CI), and the fixtures of
the daemon tests (`model_file`, `sockdir`; their helpers are in `daemon_helpers`)."""

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from daemon_helpers import write_model

# CI runs the same examples every time (derandomize): a property broken by a change fails
# there reproducibly; local runs keep exploring new examples.
settings.register_profile(
    "ci",
    max_examples=300,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", max_examples=200, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture
def model_file(tmp_path: Path) -> Path:
    """A valid model file (`daemon_helpers.write_model`) in the test's own folder."""
    return write_model(tmp_path / "model.json")


@pytest.fixture
def sockdir() -> Iterator[Path]:
    """A short folder for the daemon's socket (AF_UNIX paths <= 107 bytes), removed after."""
    d = Path(tempfile.mkdtemp(prefix="smactl-d-", dir="/tmp"))
    yield d
    shutil.rmtree(d, ignore_errors=True)
