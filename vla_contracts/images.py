"""``sensor_msgs/Image`` -> numpy RGB, the one image decoder of the stack (no ROS needed).

Works on any object with the message's fields (``height``, ``width``, ``step``, ``encoding``,
``data``): an rclpy message in the policy node, an ``mcap_ros2`` decoded message when reading
a bag (:mod:`vla_contracts.bags.streams`). Rows may be padded (``step`` >= ``3 * width`` bytes); the padding is dropped.
"""
from __future__ import annotations

from typing import Any

import numpy as np

ENCODINGS = ("rgb8", "bgr8")


def image_to_rgb(msg: Any) -> np.ndarray:
    """Decode one image to a new uint8 (H, W, 3) RGB array (``bgr8`` is reordered).

    Raises:
        ValueError: another encoding (lists the supported ones) or a data size that does not
            match ``height`` rows of ``step`` bytes.
    """
    enc = str(msg.encoding).lower()
    if enc not in ENCODINGS:
        raise ValueError(f"image encoding {msg.encoding!r} not supported; use 'rgb8' or "
                               "'bgr8'")
    buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if msg.step < msg.width * 3 or buf.size != msg.step * msg.height:
        raise ValueError(f"image data of {buf.size} bytes does not match {msg.height} rows "
                               f"x step {msg.step}")
    rgb = buf.reshape(msg.height, msg.step)[:, : msg.width * 3].reshape(msg.height, msg.width, 3)
    return rgb[..., ::-1].copy() if enc == "bgr8" else rgb.copy()
