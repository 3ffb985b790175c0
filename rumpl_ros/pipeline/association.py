"""Association seam: which 2D person in each view belongs to which 3D person.

Single-person policy (this module): in every view, the person with the largest
summed keypoint confidence. Multi-person association replaces
``associate_single`` with a function of the same signature.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from rumpl_ros.types import Detections2D

__all__ = ["Association", "associate_single"]


class Association(NamedTuple):
    """One 3D person: per camera name, the index of its 2D person in that view's detections."""

    members: dict[str, int]
    track_hint: str = ""


def associate_single(views: Mapping[str, Detections2D], *, min_keypoints: int = 1) -> list[Association]:
    """Pick the most confident person per view and group them as one person.

    Args:
        views: camera name -> detections of one synchronised set.
        min_keypoints: a view contributes only if its best person has at least this many keypoints.

    Returns:
        ``[]`` when no view has a usable person, else one ``Association``.
    """
    members: dict[str, int] = {}
    for camera, det in views.items():
        if det.num_persons == 0:
            continue
        score = det.confidence.sum(axis=1)
        count = (det.confidence > 0).sum(axis=1)
        score = np.where(count >= min_keypoints, score, -1.0)
        best = int(np.argmax(score))
        if score[best] > 0:
            members[camera] = best
    return [Association(members)] if members else []
