"""Optional compiled kernels of the lifter's preprocessing and the association (plain C99, loaded with ``ctypes``).

``lift_prep`` (``kernels``): ``model.features.build_inputs`` with the default robust
triangulation in one C call (same results as the numpy code to rounding;
``docs/geometry.md``).

``undistort``: ``geometry.projection.pixels_to_normalized_many`` for pinhole, plumb_bob
and rational_polynomial cameras in one C call (OpenCV's iteration reproduced bit for bit,
then the same re-distortion check and Newton polish). Its own ``available()`` /
``unavailable_reason()`` are in ``rumpl_ros.native.undistort``.

``pair_costs``: ``pipeline.multi_association._pair_list_costs`` (the multi-person
association's ray-distance pair costs over all detection pairs of a set) in one C call
(the numpy arithmetic operation by operation: the same costs bit for bit where numpy's
products round as the kernel's). Its own ``available()`` / ``unavailable_reason()`` are in
``rumpl_ros.native.pair_costs``.

``clustering``: ``pipeline.multi_association._merge_clusters`` (the association's greedy
average-linkage merges and the detections' cluster labels) in one C call (the numpy
arithmetic element by element: the same labels, costs and links bit for bit). Its own
``available()`` / ``unavailable_reason()`` are in ``rumpl_ros.native.clustering``.

The numpy functions are the references; ``rumpl_ros.model.preprocessing.select`` is the
one place that chooses between them and these kernels, and wraps the kernels so that
they take every input the references take.

The kernels are built by ``setup.py`` (``pip install -e .``, colcon) where a C compiler
is found; without one the install still succeeds and :func:`available` is False, with
the reason in :func:`unavailable_reason`.
"""

from . import clustering, kernels, pair_costs, undistort
from .kernels import LiftPrep, available, lift_prep, unavailable_reason

__all__ = ["LiftPrep", "available", "clustering", "kernels", "lift_prep", "pair_costs", "unavailable_reason",
           "undistort"]
