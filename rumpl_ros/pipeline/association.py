"""Association seam: which 2D person in each view belongs to which 3D person.

Single-person policy (``best_person``, the default of ``LiftingPipeline`` with
``multi_person`` off): group the 2D persons of all views into people by ray geometry
(``multi_association.associate_multi``, the same grouping as multi-person mode) and lift
only the best one: the person seen by the most cameras, then the one with the largest
summed keypoint confidence. Every view of the output skeleton is therefore the same
person, also when several people are in the room; taking each view's most confident
2D person instead (``associate_single``) mixes people whenever the views disagree on
who is most confident.

``associate_single`` is kept for custom use (``LiftingPipeline(associate=...)``) with a
rig known to see one person at most; multi-person association replaces either with a
function of the same signature.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from rumpl_ros.types import Detections2D

__all__ = ["Association", "associate_single", "best_person", "summed_confidence"]


class Association(NamedTuple):
    """One 3D person: per camera name, the index of its 2D person in that view's detections."""

    members: dict[str, int]
    track_hint: str = ""


def associate_single(views: Mapping[str, Detections2D], *, min_keypoints: int = 1) -> list[Association]:
    """Pick the most confident person per view and group them as one person.

    The views' picks are not checked against each other: with several people in the
    room they may be different people (``best_person`` is the pipeline's policy).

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


def summed_confidence(association: Association, views: Mapping[str, Detections2D]) -> float:
    """Sum of the keypoint confidences of every member detection of ``association`` (views it names only)."""
    return float(sum(views[c].confidence[i].sum() for c, i in association.members.items() if c in views))


def best_person(associations: Sequence[Association], views: Mapping[str, Detections2D]) -> list[Association]:
    """The single-person policy: of the people a cross-view association found, the best seen one.

    Best: the most member cameras, then the largest ``summed_confidence``; ties keep the
    association's order (``associate_multi`` returns a deterministic order).

    Args:
        associations: people of one set, each one person in every view it names.
        views: camera name -> the detections the associations index.

    Returns:
        ``[]`` without people, else a list of the one best ``Association``.
    """
    if not associations:
        return []
    scores = [(len(a.members), summed_confidence(a, views)) for a in associations]
    best = max(range(len(associations)), key=lambda k: (scores[k][0], scores[k][1], -k))
    return [associations[best]]
