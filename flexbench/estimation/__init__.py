"""Estimators shared by the controllers: the continuous-discrete EKF (on filterpy), its process
models, the shaping filter (23) of the paper and a dirty-derivative velocity filter."""

from .derivative import DirtyDerivative
from .ekf import ContinuousDiscreteEKF, discretize
from .process import ElasticProcess, RigidShapingProcess
from .shaping import ShapingFilter

__all__ = [
    "ContinuousDiscreteEKF",
    "discretize",
    "ElasticProcess",
    "RigidShapingProcess",
    "ShapingFilter",
    "DirtyDerivative",
]
