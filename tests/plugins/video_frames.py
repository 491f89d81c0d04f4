"""Reading a run's video back in tests (OpenCV is installed with the test extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_mp4(path: str | Path) -> list[np.ndarray]:
    """Every frame of an MP4 file as (H, W, 3) RGB uint8 arrays."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            return frames
        frames.append(f[:, :, ::-1])
