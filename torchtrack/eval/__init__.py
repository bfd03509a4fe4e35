"""Evaluation: joint error against ground truth."""
from torchtrack.eval.metrics import JointError, JointErrorResult, joint_error

__all__ = ["JointError", "JointErrorResult", "joint_error"]
