"""Raw camera images made to match their CameraInfo's P, as image_proc's rectify does.

A camera driver publishes ``image_raw``: distorted, in the camera's own optical frame.
CameraInfo's P projects into the *rectified* image (undistorted, rotated by R for a stereo
pair), which is what LiDAR points are projected with here. A raw image is therefore
remapped once per frame (OpenCV maps built once per camera model) so that pixels and
projected points agree; at a wide lens's edges the two differ by tens of pixels otherwise.
"""

from __future__ import annotations

import numpy as np

from latte_ros.msgs_util.convert import CameraModel

PINHOLE_MODELS = ("plumb_bob", "rational_polynomial", "")
FISHEYE_MODELS = ("equidistant", "fisheye")


def needs_rectification(model: CameraModel) -> bool:
    """True when a raw image of this camera differs from its rectified one."""
    return bool(np.any(np.abs(np.ravel(model.D)) > 1e-12)) or not np.allclose(model.R, np.eye(3))


class Rectifier:
    """``rectifier(image)``: the raw RGB image remapped into P's rectified image."""

    def __init__(self, model: CameraModel) -> None:
        import cv2

        self.size = (int(model.width), int(model.height))
        K, R, P = np.asarray(model.K, float), np.asarray(model.R, float), np.asarray(model.P, float)[:, :3]
        D = np.asarray(model.D, float).ravel()
        if model.distortion_model in FISHEYE_MODELS:
            if len(D) < 4:
                raise ValueError(f"the {model.distortion_model} model needs 4 coefficients, got {len(D)}")
            self.maps = cv2.fisheye.initUndistortRectifyMap(K, D[:4], R, P, self.size, cv2.CV_32FC1)
        elif model.distortion_model in PINHOLE_MODELS:
            self.maps = cv2.initUndistortRectifyMap(K, D, R, P, self.size, cv2.CV_32FC1)
        else:
            raise ValueError(f"distortion model {model.distortion_model!r} is not one of "
                             f"{', '.join(m for m in PINHOLE_MODELS + FISHEYE_MODELS if m)}")

    def __call__(self, image: np.ndarray) -> np.ndarray:
        import cv2

        height, width = image.shape[:2]
        if (width, height) != self.size:
            raise ValueError(f"image is {width}x{height}, its camera info {self.size[0]}x{self.size[1]}")
        return cv2.remap(image, *self.maps, interpolation=cv2.INTER_LINEAR)
