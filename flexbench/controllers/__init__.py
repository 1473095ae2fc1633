"""Controllers: the interface, the registry and the built-in controllers.

Built-in names: ``rigid``, ``slow``, ``composite``, ``stochastic`` (the paper's and Spong's family),
``pd-gravity``, ``pd-online-gravity``, ``inverse-dynamics-pd`` (motor-side PD family),
``torque-passivity``, ``feedback-linearization``, ``mpc``, ``input-shaping``, and ``policy`` (a trained
policy, docs/rl.md). docs/controllers.md describes each.
"""

from .base import (
    ENTRY_POINT_GROUP,
    BatchController,
    Context,
    Controller,
    NoParams,
    SearchRange,
    make_controller,
    register,
    registry,
    resolve_controller,
    conditional_ranges,
    search_space,
    tunable,
    tunable_if_given,
)
from .composite import CompositeController, CompositeParams
from .feedback_linearization import FeedbackLinearizationController, FeedbackLinearizationParams
from .input_shaping import InputShapingController, InputShapingParams
from .inverse_dynamics_pd import InverseDynamicsPDController, InverseDynamicsPDParams
from .motor_pd import MotorPD, MotorPDParams
from .mpc import MPCController, MPCParams
from .pd_gravity import PDGravityController, PDGravityParams
from .pd_online_gravity import PDOnlineGravityController, PDOnlineGravityParams
from .slow import RigidController, SlowController, SlowParams
from .stochastic import StochasticController, StochasticParams
from .torque_passivity import TorquePassivityController, TorquePassivityParams

__all__ = [
    "ENTRY_POINT_GROUP",
    "BatchController",
    "Context",
    "Controller",
    "NoParams",
    "SearchRange",
    "make_controller",
    "register",
    "registry",
    "resolve_controller",
    "search_space",
    "conditional_ranges",
    "tunable_if_given",
    "tunable",
    "RigidController",
    "SlowController",
    "SlowParams",
    "CompositeController",
    "CompositeParams",
    "StochasticController",
    "StochasticParams",
    "PDGravityController",
    "PDGravityParams",
    "MotorPD",
    "MotorPDParams",
    "PDOnlineGravityController",
    "PDOnlineGravityParams",
    "InverseDynamicsPDController",
    "InverseDynamicsPDParams",
    "MPCController",
    "MPCParams",
    "InputShapingController",
    "InputShapingParams",
    "TorquePassivityController",
    "TorquePassivityParams",
    "FeedbackLinearizationController",
    "FeedbackLinearizationParams",
]
