"""Optional compiled kernels (plain C99, loaded with ``ctypes``).

``lift_prep``: the lifter's per-call preprocessing, ``model.features.build_inputs`` with
the default robust triangulation, in one C call (same results as the numpy code to
rounding; ``docs/geometry.md``). ``build_inputs`` uses it by itself when it is
available; ``RUMPL_NATIVE=0`` in the environment disables it (the numpy code runs).

``undistort``: ``geometry.projection.pixels_to_normalized_many`` for pinhole, plumb_bob
and rational_polynomial cameras in one C call (OpenCV's iteration reproduced bit for bit,
then the same re-distortion check and Newton polish); ``pixels_to_normalized_many`` uses
it by itself, ``RUMPL_NATIVE=0`` disables it too. Its own ``available()`` /
``unavailable_reason()`` are in ``rumpl_ros.native.undistort``.

``network`` (``lift_net.c``): the lifter network (``model.runtime._FastLifter``) in one C
call; ``model.runtime.Lifter`` runs it as its ``"native"`` backend where it reproduces the
TorchScript export (``docs/model.md`` "Network backends"). ``RUMPL_NATIVE`` does not
switch it; ``Lifter(backend=...)`` does.

The kernels are built by ``setup.py`` (``pip install -e .``, colcon) where a C compiler
is found; without one the install still succeeds and :func:`available` is False, with
the reason in :func:`unavailable_reason`.
"""

from . import undistort
from .kernels import LiftPrep, available, enabled, lift_prep, unavailable_reason

__all__ = ["LiftPrep", "available", "enabled", "lift_prep", "unavailable_reason", "undistort"]
