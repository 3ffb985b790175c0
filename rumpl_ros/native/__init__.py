"""Optional compiled kernels (plain C99, loaded with ``ctypes``).

``lift_prep``: the lifter's per-call preprocessing, ``model.features.build_inputs`` with
the default robust triangulation, in one C call (same results as the numpy code to
rounding; ``docs/geometry.md``). ``build_inputs`` uses it by itself when it is
available; ``RUMPL_NATIVE=0`` in the environment disables it (the numpy code runs).

The kernel is built by ``setup.py`` (``pip install -e .``, colcon) where a C compiler
is found; without one the install still succeeds and :func:`available` is False, with
the reason in :func:`unavailable_reason`.
"""

from .kernels import LiftPrep, available, enabled, lift_prep, unavailable_reason

__all__ = ["LiftPrep", "available", "enabled", "lift_prep", "unavailable_reason"]
