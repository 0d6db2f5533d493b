"""Decoding of deserialized ROS messages (ROS1 or ROS2, as ``rosbags`` returns them) into numpy.

Handles ``sensor_msgs/Image`` (mono8, mono16, rgb8, bgr8, rgba8, bgra8), ``sensor_msgs/CompressedImage``,
``sensor_msgs/CameraInfo`` (ROS1 ``K``/``D`` or ROS2 ``k``/``d``) and header stamps.
"""
from __future__ import annotations

import cv2
import numpy as np

from marvo.errors import MarvoError
from marvo.io.images import to_uint8

# encoding -> (channels, numpy dtype, conversion to RGB or None)
IMAGE_ENCODINGS = {
    "mono8": (1, np.uint8, None), "8uc1": (1, np.uint8, None),
    "mono16": (1, np.uint16, None), "16uc1": (1, np.uint16, None),
    "rgb8": (3, np.uint8, None), "8uc3": (3, np.uint8, None),
    "bgr8": (3, np.uint8, cv2.COLOR_BGR2RGB),
    "rgba8": (4, np.uint8, cv2.COLOR_RGBA2RGB), "bgra8": (4, np.uint8, cv2.COLOR_BGRA2RGB),
    "8uc4": (4, np.uint8, cv2.COLOR_RGBA2RGB),
}


def stamp_ns(msg: object, fallback_ns: int) -> int:
    """The message's ``header.stamp`` in ns, or ``fallback_ns`` (the bag time) when it has none or it is zero."""
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return int(fallback_ns)
    sec = getattr(stamp, "sec", getattr(stamp, "secs", 0))
    nsec = getattr(stamp, "nanosec", getattr(stamp, "nsecs", 0))
    t = int(sec) * 1_000_000_000 + int(nsec)
    return t if t > 0 else int(fallback_ns)


def decode_image(msg: object, msgtype: str, source: str) -> np.ndarray:
    """``(H, W)`` mono or ``(H, W, 3)`` RGB uint8 of an Image or CompressedImage message."""
    if msgtype.endswith("CompressedImage"):
        img = cv2.imdecode(np.frombuffer(bytes(msg.data), dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise MarvoError(f"{source}: unreadable compressed image (format {msg.format!r}); re-record as "
                             f"jpeg or png")
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB)
        return to_uint8(img, source)
    encoding = str(msg.encoding).lower()
    if encoding not in IMAGE_ENCODINGS:
        raise MarvoError(f"{source}: image encoding {msg.encoding!r} is not supported; publish one of "
                         f"{sorted(IMAGE_ENCODINGS)}")
    channels, dtype, conversion = IMAGE_ENCODINGS[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * channels * itemsize or data.size < h * step:
        raise MarvoError(f"{source}: image of {w}x{h} {encoding} has step {step} and {data.size} bytes; "
                         f"the message is truncated or its header wrong")
    rows = data[:h * step].reshape(h, step)[:, :w * channels * itemsize]
    order = ">" if int(getattr(msg, "is_bigendian", 0)) else "<"
    img = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(order) if itemsize > 1 else dtype)
    img = img.reshape(h, w, channels) if channels > 1 else img.reshape(h, w)
    img = img.astype(dtype, copy=False)
    if conversion is not None:
        img = cv2.cvtColor(img, conversion)
    return to_uint8(img, source)


def decode_depth_image(msg: object, source: str) -> np.ndarray:
    """``(H, W)`` float32 metres of a depth Image: 16UC1/mono16 millimetres or 32FC1 metres; 0 = no hit."""
    encoding = str(msg.encoding).lower()
    dtypes = {"16uc1": (np.uint16, 1e-3), "mono16": (np.uint16, 1e-3), "32fc1": (np.float32, 1.0)}
    if encoding not in dtypes:
        raise MarvoError(f"{source}: depth encoding {msg.encoding!r} is not supported; publish 16UC1 (mm) or "
                         f"32FC1 (m)")
    dtype, to_metres = dtypes[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * itemsize or data.size < h * step:
        raise MarvoError(f"{source}: depth image of {w}x{h} has step {step} and {data.size} bytes; "
                         f"the message is truncated or its header wrong")
    order = ">" if int(getattr(msg, "is_bigendian", 0)) else "<"
    rows = np.ascontiguousarray(data[:h * step].reshape(h, step)[:, :w * itemsize])
    depth = rows.view(np.dtype(dtype).newbyteorder(order)).reshape(h, w).astype(np.float32) * np.float32(to_metres)
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def camera_info_intrinsics(msg: object) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """``(K (3, 3), distortion (k,), (w, h))`` of a CameraInfo message."""
    K = np.asarray(getattr(msg, "k", getattr(msg, "K", None)), dtype=np.float64).reshape(3, 3)
    dist = np.asarray(getattr(msg, "d", getattr(msg, "D", [])), dtype=np.float64).ravel()
    return K, dist, (int(msg.width), int(msg.height))
