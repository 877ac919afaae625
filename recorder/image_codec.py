"""JPEG for camera frames, chosen by measurement: ``benchmarks/bench_recording.py`` encodes the same
rendered frames as JPEG q90 (OpenCV), HDF5 lzf and HDF5 gzip-1 and reports time, size and PSNR per
image (results in ``benchmarks/results/recording.md``); JPEG was the fastest and by far the smallest,
at about 41 dB. OpenCV's encoder releases the GIL, so a small thread pool encodes beside the loop.
"""

from __future__ import annotations

import cv2
import numpy as np

from robots.errors import ConfigError


def encode_jpeg(rgb: np.ndarray, quality: int = 90) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> JPEG bytes as a uint8 array."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ConfigError(f"camera image must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    )
    if not ok:
        raise ConfigError("JPEG encoding failed")
    return buf.reshape(-1)


def decode_jpeg(data: np.ndarray | bytes) -> np.ndarray:
    """JPEG bytes -> (H, W, 3) uint8 RGB."""
    arr = (
        np.frombuffer(bytes(data), dtype=np.uint8) if isinstance(data, bytes) else np.asarray(data, np.uint8)
    )
    bgr = cv2.imdecode(arr, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ConfigError("not a decodable JPEG image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
