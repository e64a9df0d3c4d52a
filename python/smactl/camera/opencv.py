"""The lazy OpenCV import and the error every camera part raises."""

from __future__ import annotations

import functools
from typing import Any


class CameraError(Exception):
    """A camera input or setting the user can fix (the file, key or value and what was
    expected); printed by the CLI as one line."""


@functools.cache
def cv2() -> Any:
    """The `cv2` module, imported on first use; a `CameraError` naming the extra when absent."""
    try:
        import cv2 as module
    except ImportError as e:
        raise CameraError(
            f"the camera needs OpenCV ({e}): install the extra with "
            "`pip install 'smactl[camera]'` (opencv-python-headless)"
        ) from None
    return module
