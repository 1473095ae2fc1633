"""The controller interface, the context a controller is given, and the controller registry.

A controller sees only what a real one would: at :meth:`Controller.reset` a :class:`Context` with the
nominal model (the *assumed* arm), the control period, the measurement layout and a seeded
Generator; then at every control instant :meth:`Controller.step` gets the time, the measurement
vector ``y`` and the reference ``ref`` (``ref[j]`` the j-th derivative of theta_d, shape (5, n)) and
returns the motor torque, shape (n,), in N m. It never sees the plant's MjData or true parameters.

Built-in controllers are :class:`BatchController` subclasses: written once for B episodes at a time
(arrays with a leading batch axis), so the same code serves one episode (B = 1) and a batch of
episodes stepped together (docs/performance.md). A user's controller may subclass either.

Parameters dataclasses declare the search range of each tunable field in the field's metadata
(:func:`tunable`, read by :func:`search_space`): the equal-budget tuner draws from these ranges.

Controllers are found by registry name (``rigid``, ``slow``, ...), by an import path
``package.module:ClassName``, or through the entry-point group ``flexbench.controllers``.
"""

from __future__ import annotations

import abc
import dataclasses
import importlib
import math
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from ..config import from_mapping
from ..errors import FlexbenchError, ParameterError, RegistryError, describe, reraise_interrupt
from ..measurement import MeasurementLayout
from ..nominal import NominalModel

__all__ = [
    "Context",
    "Controller",
    "BatchController",
    "SearchRange",
    "tunable",
    "search_space",
    "conditional_ranges",
    "tunable_if_given",
    "per_joint_fields",
    "NoParams",
    "register",
    "registry",
    "resolve_controller",
    "make_controller",
    "ENTRY_POINT_GROUP",
]

ENTRY_POINT_GROUP = "flexbench.controllers"


@dataclass(frozen=True)
class Context:
    """What a controller knows when an episode starts.

    Attributes
    ----------
    nominal : NominalModel
        The arm as the controller assumes it to be (its own MuJoCo model and data).
    dt : float
        Control period (s).
    layout : MeasurementLayout
        Channels of ``y`` and their declared noise levels.
    n_joints : int
    rng : numpy.random.Generator
        The controller's own seeded random stream.
    n_steps : int
        Number of control instants in the episode.
    ref0 : ndarray, shape (5, n)
        The reference at t = 0 (where the arm starts, at rest).
    identify : callable or None
        ``identify()`` runs the hammer-impact identification experiment on the real arm (once per
        scenario, cached) and returns its :class:`~flexbench.estimation.shaping.ShapingFilter`; it
        gives the controller the experiment's result, never the plant.
    """

    nominal: NominalModel
    dt: float
    layout: MeasurementLayout
    n_joints: int
    rng: np.random.Generator
    n_steps: int
    ref0: np.ndarray
    identify: Callable[[], Any] | None = None


@dataclass(frozen=True)
class SearchRange:
    """Where the tuner may look for a parameter: ``low <= value <= high`` (log-uniform if ``log``).

    For a per-joint parameter the range applies to each joint's value.
    """

    low: float
    high: float
    log: bool = False
    integer: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"search range [{self.low!r}, {self.high!r}]: need finite low < high")
        if self.log and self.low <= 0:
            raise ValueError(f"search range [{self.low!r}, {self.high!r}]: a log range needs low > 0")

    def __str__(self) -> str:
        return f"[{self.low:g}, {self.high:g}]" + (" log" if self.log else "") + (" int" if self.integer else "")


def tunable(default: Any, low: float, high: float, *, log: bool = False, integer: bool = False) -> Any:
    """A dataclass field with a default and the search range of the tuner (in the field metadata)."""
    return dataclasses.field(default=default, metadata={"search": SearchRange(low, high, log, integer)})


def tunable_if_given(low: float, high: float, *, replaces: tuple[str, ...] = (), log: bool = False) -> Any:
    """A dataclass field that defaults to ``None`` (unused); given a value, the tuner searches it in
    ``[low, high]`` instead of the fields it ``replaces`` (an alternative parametrisation of them)."""
    return dataclasses.field(default=None, metadata={"search_if_given": SearchRange(low, high, log),
                                                     "replaces": tuple(replaces)})


def search_space(params_cls: type) -> dict[str, SearchRange]:
    """The declared search ranges of a Params dataclass, ``{field name: SearchRange}`` in field order
    (without the fields of :func:`tunable_if_given`: see :func:`conditional_ranges`)."""
    return {f.name: f.metadata["search"] for f in dataclasses.fields(params_cls) if "search" in f.metadata}


def conditional_ranges(params_cls: type) -> dict[str, tuple[SearchRange, tuple[str, ...]]]:
    """The :func:`tunable_if_given` fields of a Params dataclass: ``{field: (range, fields it replaces)}``."""
    return {f.name: (f.metadata["search_if_given"], f.metadata["replaces"])
            for f in dataclasses.fields(params_cls) if "search_if_given" in f.metadata}


def per_joint_fields(params_cls: type) -> list[str]:
    """The per-joint fields of a Params dataclass: those annotated ``float | tuple[float, ...]`` (one
    value for all joints, or one per joint), in field order."""
    hints = typing.get_type_hints(params_cls)
    out = []
    for f in dataclasses.fields(params_cls):
        args = typing.get_args(hints[f.name])
        if float in args and any(typing.get_origin(a) is tuple and typing.get_args(a)[-1:] == (Ellipsis,)
                                 for a in args):
            out.append(f.name)
    return out


@dataclass(frozen=True)
class NoParams:
    """A controller without parameters."""


class Controller(abc.ABC):
    """Base class of all controllers; subclass it and implement :meth:`reset` and :meth:`step`.

    Class attributes
    ----------------
    Params : dataclass type
        Frozen dataclass of the controller's parameters, all with defaults.
    requires : tuple of str
        Measurement channels the controller needs (checked at reset).
    """

    Params: ClassVar[type] = NoParams
    requires: ClassVar[tuple[str, ...]] = ("theta",)
    name: ClassVar[str] = ""

    def __init__(self, params: Any = None, **values: Any) -> None:
        # Controller(params) with a Params instance, or Controller(kp=..., kd=...) with its fields
        # (validated as a suite's [params] table is, ParameterError naming the key)
        if values:
            if params is not None:
                raise TypeError(f"{type(self).__name__}: give a Params instance or keyword values, not both")
            params = from_mapping(self.Params, values, where=type(self).__name__)
        self.params = self.Params() if params is None else params
        #: Flat telemetry buffer (or None), updated in place by :meth:`step`, recorded by the harness.
        self.telemetry: np.ndarray | None = None
        #: ``name -> slice`` into :attr:`telemetry`.
        self.telemetry_slices: dict[str, slice] = {}

    @abc.abstractmethod
    def reset(self, context: Context) -> None:
        """Prepare for a new episode (design gains, initialise estimators)."""

    @abc.abstractmethod
    def step(self, t: float, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """Torque for this control instant.

        Parameters
        ----------
        t : float
            Time (s).
        y : ndarray, shape (n_y,)
            Measurement (layout in the context).
        ref : ndarray, shape (5, n)
            theta_d and its first four derivatives (rad/s^j).

        Returns
        -------
        ndarray, shape (n,)
            Motor torque (N m).
        """

    def uses_identification(self) -> bool:
        """Whether :meth:`reset` will call ``context.identify()`` (the runner then runs each scenario's
        identification experiment once, before the episodes). The default: no."""
        return False

    def episode_summary(self) -> dict[str, float]:
        """Extra per-episode numbers for the results, ``{column name: value}`` (default: none).

        Called by the harness after the episode's loop (also when it ended early), before
        :meth:`close`; the values join the episode's metrics as extra result columns (e.g. the
        ``remote`` controller's ``remote_misses``). Names must not be those of
        :data:`flexbench.metrics.METRICS`.
        """
        return {}

    def close(self) -> None:
        """Release what :meth:`reset` acquired (processes, sockets, files); the harness calls it when
        the episode ends, however it ends. The default does nothing."""

    def check_inputs(self) -> None:
        """Validate external inputs named by the parameters (files), before any episode runs.

        Called when a suite is loaded, so that a bad input file is a load error (exit code 2) rather
        than a failed episode. The default checks nothing.
        """

    def check_setup(self, n_joints: int, dt: float, n_steps: int) -> None:
        """Refuse parameters that cannot work on an arm of ``n_joints`` joints at the control period
        ``dt`` (s) for ``n_steps`` instants, with a one-line :class:`ParameterError`.

        Called when a suite is loaded, once per distinct (joints, period, length) of its scenarios, so
        that a parameter of the wrong length or one that would make :meth:`reset` allocate without
        bound is a load error (exit code 2), not a failed episode. The default checks that every
        per-joint parameter (a field annotated ``float | tuple[float, ...]``) holds one value per
        joint; a controller that allocates with its parameters (a horizon, a delay line) adds its
        bounds and calls ``super().check_setup``.
        """
        for name in per_joint_fields(type(self.params)):
            v = getattr(self.params, name)
            if isinstance(v, tuple) and len(v) != n_joints:
                raise ParameterError(f"{name} = {list(v)!r}: {len(v)} value(s) for an arm of {n_joints} joint(s); "
                                     f"give one number for all joints or {n_joints}")

    # -- helpers for subclasses ------------------------------------------------------------

    def check_channels(self, layout: MeasurementLayout) -> None:
        """Raise ParameterError if a channel in :attr:`requires` is not measured."""
        missing = [c for c in self.requires if not layout.has(c)]
        if missing:
            raise ParameterError(f"controller {self.name or type(self).__name__!r} needs the measurement "
                                 f"channel(s) {', '.join(missing)}; the scenario measures "
                                 f"{', '.join(layout.channels)}")

    def declare_telemetry(self, **widths: int) -> SimpleNamespace:
        """Allocate :attr:`telemetry` with the named signals; returns writable views, one per name."""
        total = sum(widths.values())
        self.telemetry = np.zeros(total)
        self.telemetry_slices = {}
        views = {}
        i = 0
        for key, w in widths.items():
            self.telemetry_slices[key] = slice(i, i + w)
            views[key] = self.telemetry[i:i + w]
            i += w
        return SimpleNamespace(**views)


class BatchController(Controller):
    """A controller written once for B episodes at a time: every array has a leading batch axis.

    Implement :meth:`reset_batch` and :meth:`step_batch`; :meth:`reset` and :meth:`step` (one
    episode) are B = 1 of them, so the per-episode and the batched run execute the same code. Rows
    must never mix: episode ``b``'s torque depends only on its own context, measurements and reference.

    Class attributes as for :class:`Controller`. After :meth:`reset_batch`, :attr:`batch_size` is B
    and :attr:`telemetry_batch` (shape (B, n_telemetry)) holds every episode's telemetry;
    :attr:`telemetry` is its first row.
    """

    batched: ClassVar[bool] = True

    def __init__(self, params: Any = None, **values: Any) -> None:
        super().__init__(params, **values)
        self.batch_size = 0
        self.telemetry_batch: np.ndarray | None = None

    def reset(self, context: Context) -> None:
        self.reset_batch((context,))

    def step(self, t: float, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        return self.step_batch(t, y[None], ref[None])[0]

    @abc.abstractmethod
    def reset_batch(self, contexts: Sequence[Context]) -> None:
        """Prepare for B new episodes, one context each (call :meth:`begin_batch` first)."""

    @abc.abstractmethod
    def step_batch(self, t: float, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """Torques of all episodes at this control instant.

        Parameters
        ----------
        t : float
            Time (s), the same for every episode of a batch.
        y : ndarray, shape (B, n_y)
            Measurements (layout in the contexts).
        ref : ndarray, shape (B, 5, n)
            theta_d and its first four derivatives (rad/s^j).

        Returns
        -------
        ndarray, shape (B, n)
            Motor torques (N m).
        """

    def begin_batch(self, contexts: Sequence[Context]) -> Context:
        """Check that the contexts can share a batch and return the first one.

        A batch shares its control period, joint count, episode length and measured channels; the
        nominal models, noise levels, generators and references are per episode.
        """
        contexts = tuple(contexts)
        if not contexts:
            raise ParameterError("a batch needs at least one episode")
        c0 = contexts[0]
        for c in contexts[1:]:
            if (c.dt, c.n_joints, c.n_steps, c.layout.channels) != (c0.dt, c0.n_joints, c0.n_steps,
                                                                     c0.layout.channels):
                raise ParameterError("the episodes of a batch must share dt, joints, length and channels")
        self.check_channels(c0.layout)
        self.batch_size = len(contexts)
        return c0

    def declare_telemetry(self, **widths: int) -> SimpleNamespace:
        """Allocate :attr:`telemetry_batch` with the named signals; returns writable views, one per
        name, each of shape (B, width)."""
        B = max(1, self.batch_size)
        total = sum(widths.values())
        self.telemetry_batch = np.zeros((B, total))
        self.telemetry = self.telemetry_batch[0]
        self.telemetry_slices = {}
        views = {}
        i = 0
        for key, w in widths.items():
            self.telemetry_slices[key] = slice(i, i + w)
            views[key] = self.telemetry_batch[:, i:i + w]
            i += w
        return SimpleNamespace(**views)


def noise_std(contexts: Sequence[Context], channel: str) -> np.ndarray:
    """The declared noise standard deviation of ``channel`` in each context, shape (B,)."""
    return np.array([c.layout.std(channel) for c in contexts], dtype=float)


# -- the registry ------------------------------------------------------------------------------

_REGISTRY: dict[str, type[Controller]] = {}


def register(name: str) -> Callable[[type[Controller]], type[Controller]]:
    """Class decorator: register a controller under ``name`` (a duplicate name is an error)."""

    def deco(cls: type[Controller]) -> type[Controller]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise RegistryError(f"controller name {name!r} is already registered by {_REGISTRY[name].__module__}")
        if not (isinstance(cls, type) and issubclass(cls, Controller)):
            raise RegistryError(f"{cls!r} is not a flexbench Controller subclass")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def registry() -> dict[str, type[Controller]]:
    """All controllers by name: the built-in ones and those of installed entry points."""
    from . import _builtin  # noqa: F401  (registers the built-in controllers)

    out = dict(_REGISTRY)
    for name, ep in _entry_points().items():
        if name not in out:
            try:
                out[name] = _check_class(ep.load(), f"entry point {name!r} ({ep.value})")
            except Exception:  # noqa: BLE001  (a broken plug-in must not break the listing)
                continue
    return out


def _check_class(obj: Any, where: str) -> type[Controller]:
    if not (isinstance(obj, type) and issubclass(obj, Controller)):
        raise RegistryError(f"{where} is not a flexbench Controller subclass")
    if not obj.name:
        obj.name = where
    return obj


def resolve_controller(spec: str) -> type[Controller]:
    """The controller class for a registry name, ``package.module:ClassName`` or entry-point name."""
    from . import _builtin  # noqa: F401

    if spec in _REGISTRY:
        return _REGISTRY[spec]
    if ":" in spec:
        module_name, _, attr = spec.partition(":")
        try:
            module = importlib.import_module(module_name)
        except BaseException as exc:  # noqa: BLE001  (a plug-in's import may do anything)
            reraise_interrupt(exc)
            raise RegistryError(f"controller {spec!r}: cannot import module {module_name!r} "
                                f"({describe(exc)})") from None
        obj = getattr(module, attr, None)
        if obj is None:
            raise RegistryError(f"controller {spec!r}: module {module_name!r} has no attribute {attr!r}")
        cls = _check_class(obj, f"controller {spec!r}")
        if cls.name == f"controller {spec!r}":
            cls.name = spec
        return cls
    eps = _entry_points()
    if spec in eps:
        try:
            obj = eps[spec].load()
        except BaseException as exc:  # noqa: BLE001
            reraise_interrupt(exc)
            raise RegistryError(f"controller {spec!r}: entry point {eps[spec].value!r} fails to load "
                                f"({describe(exc)})") from None
        cls = _check_class(obj, f"entry point {spec!r}")
        cls.name = cls.name if cls.name != f"entry point {spec!r}" else spec
        return cls
    allowed = ", ".join(sorted(set(_REGISTRY) | set(eps)))
    raise RegistryError(f"unknown controller {spec!r}; allowed: {allowed}, or an import path "
                        "package.module:ClassName")


def make_controller(spec: str, params: Mapping[str, Any] | None = None) -> Controller:
    """Instantiate a controller with its parameters dataclass built from ``params``."""
    cls = resolve_controller(spec)
    Params = cls.Params
    if not dataclasses.is_dataclass(Params):
        raise RegistryError(f"controller {spec!r}: Params must be a dataclass")
    values = from_mapping(Params, params or {}, where=f"params.{spec}")
    try:
        return cls(values)
    except FlexbenchError:
        raise
    except BaseException as exc:  # noqa: BLE001  (a plug-in's constructor may do anything)
        reraise_interrupt(exc)
        raise ParameterError(f"controller {spec!r}: its constructor raised {describe(exc)}") from None
