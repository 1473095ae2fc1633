"""Estimators shared by the controllers: the continuous-discrete EKF for B episodes at once, its
process models, the shaping filter (23) of the paper and a dirty-derivative velocity filter."""

from .derivative import DirtyDerivative
from .ekf import BatchEKF, discretize
from .process import ElasticProcess, RigidShapingProcess
from .shaping import ShapingFilter

__all__ = [
    "BatchEKF",
    "discretize",
    "ElasticProcess",
    "RigidShapingProcess",
    "ShapingFilter",
    "DirtyDerivative",
]
