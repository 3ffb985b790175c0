"""MediaPipe BlazePose (legacy ``solutions.pose``) on a person crop, reported as COCO-17.

Needs the ``mhp`` extra (``mediapipe==0.10.21``: the last release with the legacy
API and its models inside the wheel). ``model_complexity=1`` is the
``pose_landmark_full`` model; ``static_image_mode`` runs the person detector
on every crop (no tracking between unrelated views).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..skeleton import BLAZEPOSE33_TO_COCO17
from .extra import require_mhp_extra

__all__ = ["Detection", "MediaPipePose"]


class Detection(NamedTuple):
    """One person found in a crop.

    Attributes:
        pixels: (17, 2) COCO-17 keypoints in the full image, pixels (OpenCV convention:
            pixel centres at integers).
        confidence: (17,) MediaPipe visibility in [0, 1].
    """

    pixels: np.ndarray
    confidence: np.ndarray


class MediaPipePose:
    """A reusable MediaPipe pose estimator (one per process: its graph is not cheap to build).

    Args:
        model_complexity: 0 lite, 1 full, 2 heavy.
        min_detection_confidence: person detector threshold.
    """

    def __init__(self, model_complexity: int = 1, min_detection_confidence: float = 0.5) -> None:
        require_mhp_extra()
        import mediapipe as mp

        self._pose = mp.solutions.pose.Pose(
            static_image_mode=True,
            model_complexity=int(model_complexity),
            enable_segmentation=False,
            min_detection_confidence=float(min_detection_confidence),
        )

    def close(self) -> None:
        self._pose.close()

    def __enter__(self) -> MediaPipePose:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def detect(self, crop_rgb: np.ndarray, crop_origin_px: tuple[float, float], crop_scale: float) -> Detection | None:
        """Run the estimator on a crop and map the keypoints back to the full image.

        Args:
            crop_rgb: (h, w, 3) uint8 RGB crop.
            crop_origin_px: full-image pixel coordinates ``(u, v)`` of the crop's pixel (0, 0) centre.
            crop_scale: crop pixels per full-image pixel (the crop may be rendered smaller).

        Returns:
            The detection, or None when no person was found.
        """
        img = np.ascontiguousarray(crop_rgb, dtype=np.uint8)
        result = self._pose.process(img)
        if result.pose_landmarks is None:
            return None
        h, w = img.shape[:2]
        lm = result.pose_landmarks.landmark
        xy = np.array([[p.x * w - 0.5, p.y * h - 0.5] for p in lm], dtype=np.float64)  # crop pixels, centres at ints
        vis = np.array([p.visibility for p in lm], dtype=np.float64)
        full = np.asarray(crop_origin_px, dtype=np.float64) + xy / float(crop_scale)
        return Detection(full[BLAZEPOSE33_TO_COCO17], np.clip(vis[BLAZEPOSE33_TO_COCO17], 0.0, 1.0))
