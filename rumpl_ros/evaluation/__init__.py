"""Evaluation metrics: MPJPE, PA-MPJPE, PCK (numpy, metres in, millimetres out)."""

from .metrics import JointErrors, joint_errors_m, mpjpe_mm, pa_align, pck, summarize

__all__ = ["JointErrors", "joint_errors_m", "mpjpe_mm", "pa_align", "pck", "summarize"]
