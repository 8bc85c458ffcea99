"""sensor_msgs/Image <-> numpy (H, W[, C]) arrays, honouring row ``step`` padding, and
sensor_msgs/CompressedImage (JPEG, PNG: what image_transport's ``compressed`` records) -> RGB."""

from __future__ import annotations

from typing import Any

import numpy as np

from latte_ros.msgs_util.pointcloud2 import MalformedMessageError, _as_bytes

# encoding -> (channels, numpy base type)
ENCODINGS: dict[str, tuple[int, np.dtype]] = {
    "rgb8": (3, np.dtype(np.uint8)), "bgr8": (3, np.dtype(np.uint8)),
    "rgba8": (4, np.dtype(np.uint8)), "bgra8": (4, np.dtype(np.uint8)),
    "mono8": (1, np.dtype(np.uint8)), "mono16": (1, np.dtype(np.uint16)),
    "8UC1": (1, np.dtype(np.uint8)), "8UC3": (3, np.dtype(np.uint8)),
    "16UC1": (1, np.dtype(np.uint16)), "32FC1": (1, np.dtype(np.float32)),
}


def decode_image(msg: Any) -> np.ndarray:
    """(H, W) or (H, W, C) array in the message's own channel order."""
    encoding = str(msg.encoding)
    if encoding not in ENCODINGS:
        raise MalformedMessageError(f"unsupported image encoding {encoding!r} (supported: {sorted(ENCODINGS)})")
    channels, base = ENCODINGS[encoding]
    base = base.newbyteorder(">" if msg.is_bigendian else "<")
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * channels * base.itemsize
    if step < row_bytes:
        raise MalformedMessageError(f"image step {step} < width {width} x {channels} x {base.itemsize} bytes")
    data = _as_bytes(msg.data)
    if len(data) != step * height:
        raise MalformedMessageError(f"image data has {len(data)} bytes, expected step {step} x height {height}")
    rows = np.frombuffer(data, dtype=np.uint8).reshape(height, step)[:, :row_bytes]
    image = np.ascontiguousarray(rows).view(base).reshape(height, width, channels)
    return image[:, :, 0] if channels == 1 else image


def to_rgb(image: np.ndarray, encoding: str) -> np.ndarray:
    """uint8 RGB (H, W, 3) from any supported encoding."""
    if encoding in ("rgb8", "8UC3"):
        return image
    if encoding == "bgr8":
        return image[:, :, ::-1]
    if encoding == "rgba8":
        return image[:, :, :3]
    if encoding == "bgra8":
        return image[:, :, 2::-1]
    gray = image if image.dtype == np.uint8 else (image.astype(np.float64) / max(image.max(), 1) * 255).astype(np.uint8)
    return np.repeat(gray[:, :, None], 3, axis=2)


def encode_image_fields(image: np.ndarray, encoding: str) -> tuple[int, int, int, bytes]:
    """(height, width, step, bytes) of an array in ``encoding``; checks shape and dtype."""
    if encoding not in ENCODINGS:
        raise ValueError(f"unsupported image encoding {encoding!r}")
    channels, base = ENCODINGS[encoding]
    image = np.ascontiguousarray(image)
    actual_channels = 1 if image.ndim == 2 else image.shape[2]
    if actual_channels != channels or image.dtype.newbyteorder("=") != base:
        raise ValueError(f"{encoding} needs {channels} channel(s) of {base}, got shape {image.shape} {image.dtype}")
    height, width = image.shape[:2]
    return height, width, width * channels * base.itemsize, image.astype(base.newbyteorder("<"), copy=False).tobytes()


def decode_compressed_rgb(msg: Any) -> np.ndarray:
    """uint8 RGB (H, W, 3) of a CompressedImage. ``format`` is "jpeg"/"png" or image_transport's
    "<encoding>; <codec> compressed <encoding>"; the codec is read from the data itself.
    compressedDepth (a depth codec with its own header) is refused."""
    fmt = str(getattr(msg, "format", ""))
    if "compressedDepth" in fmt:
        raise MalformedMessageError(f"compressedDepth images are not supported (format {fmt!r})")
    data = np.frombuffer(_as_bytes(msg.data), dtype=np.uint8)
    if data.size == 0:
        raise MalformedMessageError(f"compressed image (format {fmt!r}) has no data")
    import cv2  # here, not above: most nodes handle no compressed image, and cv2 costs ~25 MiB a process

    image = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if image is None:
        raise MalformedMessageError(f"cannot decode {data.size} bytes of compressed image (format {fmt!r})")
    return np.ascontiguousarray(image[:, :, ::-1])


def rgb_from_msg(msg: Any) -> np.ndarray:
    """uint8 RGB of an Image or a CompressedImage (told apart by their fields)."""
    if hasattr(msg, "encoding"):
        return np.ascontiguousarray(to_rgb(decode_image(msg), str(msg.encoding)))
    return decode_compressed_rgb(msg)


def encode_compressed(image_rgb: np.ndarray, codec: str = "jpeg", quality: int = 95) -> tuple[str, bytes]:
    """(format, bytes) of an RGB image as image_transport's ``compressed`` plugin writes it."""
    if codec not in ("jpeg", "png"):
        raise ValueError(f"codec must be jpeg or png, got {codec!r}")
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if codec == "jpeg" else []
    ok, data = cv2.imencode(".jpg" if codec == "jpeg" else ".png", np.ascontiguousarray(image_rgb[:, :, ::-1]), params)
    if not ok:
        raise ValueError(f"cannot encode a {image_rgb.shape} image as {codec}")
    return f"rgb8; {codec} compressed bgr8", data.tobytes()
