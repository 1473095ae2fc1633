"""The search space of one controller for ``flexbench tune``.

It starts from the ranges that the controller's ``Params`` dataclass declares
(:func:`flexbench.controllers.base.search_space`) and is changed by the suite's
``[tune.<controller>]`` table::

    [tune.composite]
    lp = { low = 1.0, high = 100.0, log = true }   # change a declared range (missing keys are kept),
    r = { low = 0.1, high = 10.0, log = true }     # or search a parameter that declares none
    lv = 8.0                                       # fix a value (any valid value: number, list, string)
    accel_noise = false                            # drop a parameter from the search (it keeps its value)
    exclude = ["motor_noise"]                      # the same, for several
    per_joint = ["lp"]                             # one value per joint (lp[1], lp[2], ...), not one for all

A controller that wraps another (a table field ``<x>_params`` next to a field ``<x>`` naming it, such
as input-shaping's ``inner``/``inner_params``) has the wrapped controller's declared ranges searched
too, as ``inner_params.kp`` and so on (``exclude = ["inner_params.kp"]`` drops one; fixing
``inner_params = {...}`` drops them all).

A searched parameter takes one value for all joints unless it is listed in ``per_joint``; a dropped
or unsearched parameter keeps the value the suite gives it (its ``[params]``), else its default.
For a ``true``/``false`` parameter, ``key = false`` fixes the value (it has no range to drop).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, get_args, get_origin, get_type_hints

from ..controllers.base import (SearchRange, conditional_ranges, make_controller, resolve_controller,
                               search_space)
from ..errors import FlexbenchError, ScenarioError
from ..scenario import ControllerSpec

__all__ = ["Dimension", "SearchSpace", "build_space", "RESERVED_KEYS", "wrapped_tables"]

#: Keys of a ``[tune.<controller>]`` table that are not parameter names.
RESERVED_KEYS = ("exclude", "per_joint")
_RANGE_KEYS = ("low", "high", "log")


@dataclass(frozen=True)
class Dimension:
    """One number the tuner searches.

    Attributes
    ----------
    name : str
        The parameter's name in the study: the field (``lp``), or ``lp[j]`` for joint j (from 1), or
        ``<table>.<field>`` for a field of a wrapped controller (``inner_params.kp``).
    key : str
        The field of the controller's ``Params`` (``<table>.<field>`` for a wrapped controller's).
    joint : int or None
        The joint (0-based) of a per-joint dimension; None: one value for all joints.
    range : SearchRange
    """

    name: str
    key: str
    joint: int | None
    range: SearchRange

    def distribution(self):
        """The Optuna distribution of this dimension."""
        from optuna.distributions import FloatDistribution, IntDistribution

        r = self.range
        if r.integer:
            return IntDistribution(int(r.low), int(r.high), log=r.log)
        return FloatDistribution(r.low, r.high, log=r.log)

    def contains(self, value: Any) -> bool:
        """Whether ``value`` lies in the range (and is an integer for an integer range)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return False
        if self.range.integer and value != int(value):
            return False
        return self.range.low <= value <= self.range.high


@dataclass(frozen=True)
class SearchSpace:
    """What the tuner searches for one controller of a suite, and what it keeps.

    Attributes
    ----------
    controller : str
        The controller's name in the suite.
    target : str
        What runs (registry name, import path or entry point).
    base : tuple of (key, value)
        The suite's parameters of the controller: every trial starts from them.
    fixed : tuple of (key, value)
        Values fixed by ``[tune.<controller>]``, over ``base``.
    dimensions : tuple of Dimension
        The searched numbers, in the order of the ``Params`` fields.
    """

    controller: str
    target: str
    base: tuple[tuple[str, Any], ...]
    fixed: tuple[tuple[str, Any], ...]
    dimensions: tuple[Dimension, ...]

    def distributions(self) -> dict[str, Any]:
        """``{dimension name: Optuna distribution}``."""
        return {d.name: d.distribution() for d in self.dimensions}

    def params(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """The controller's parameters of a trial: ``base``, then ``fixed``, then the searched ``values``
        (``{dimension name: number}``; per-joint dimensions gathered into a tuple)."""
        out = {**_as_dict(self.base), **_as_dict(self.fixed)}
        per_joint: dict[str, dict[int, Any]] = {}
        for d in self.dimensions:
            v = values[d.name]
            v = int(v) if d.range.integer else float(v)
            if "." in d.key:                  # a wrapped controller's parameter, in its table
                table, sub = d.key.split(".", 1)
                out[table] = {**dict(out.get(table) or {}), sub: v}
            elif d.joint is None:
                out[d.key] = v
            else:
                per_joint.setdefault(d.key, {})[d.joint] = v
        for key, joints in per_joint.items():
            out[key] = tuple(joints[j] for j in sorted(joints))
        return out

    def start(self) -> dict[str, Any]:
        """The base parameters as dimension values, where they lie inside the ranges (the first
        trial: the suite's own parameters; a dimension whose base value is outside is sampled)."""
        current = make_controller(self.target, {**_as_dict(self.base), **_as_dict(self.fixed)}).params
        out = {}
        for d in self.dimensions:
            if "." in d.key:
                table, sub = d.key.split(".", 1)
                v = getattr(_wrapped_params(current, table), sub)
            else:
                v = getattr(current, d.key)
            if isinstance(v, tuple):
                if d.joint is not None and d.joint < len(v):
                    v = v[d.joint]
                elif d.joint is None and len(set(v)) == 1:
                    v = v[0]
                else:
                    continue
            if d.contains(v):
                out[d.name] = v
        return out

    def to_json(self) -> dict:
        """The space as plain data (for the study's settings and tune.json)."""
        return {"target": self.target, "base": [[k, _plain(v)] for k, v in self.base],
                "fixed": [[k, _plain(v)] for k, v in self.fixed],
                "dimensions": [{"name": d.name, "low": d.range.low, "high": d.range.high, "log": d.range.log,
                                "integer": d.range.integer} for d in self.dimensions]}


def wrapped_tables(params: Any) -> dict[str, str]:
    """The wrapped controllers of a Params instance: ``{table field: the controller it names}`` for
    each field ``<x>_params`` (a table) next to a field ``<x>`` naming a controller (the convention of
    controllers that wrap another, e.g. input-shaping's ``inner`` and ``inner_params``)."""
    out = {}
    for f in dataclasses.fields(params):
        if f.name.endswith("_params") and isinstance(getattr(params, f.name), dict):
            target = getattr(params, f.name.removesuffix("_params"), None)
            if isinstance(target, str) and target:
                out[f.name] = target
    return out


def _wrapped_params(params: Any, table: str) -> Any:
    """The wrapped controller's validated Params (its defaults under the table's values)."""
    return resolve_controller(wrapped_tables(params)[table]).Params(**getattr(params, table))


def _as_dict(pairs: tuple[tuple[str, Any], ...]) -> dict[str, Any]:
    """Frozen ``(key, value)`` pairs (as in ControllerSpec.params) as a plain mapping."""
    return ControllerSpec("", pairs).param_dict


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _accepts(tp: Any, kind: type) -> bool:
    """Whether the annotation ``tp`` admits ``kind`` (``float``, ``int``, ``tuple`` or ``dict``)."""
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return any(_accepts(a, kind) for a in get_args(tp))
    if kind in (tuple, dict):
        return origin is kind or tp is kind
    return tp is kind


def _names(value: Any, key: str, where: str, fields: list[str]) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ScenarioError(f"{where}: {key} must be a list of parameter names")
    for v in value:
        if v not in fields:
            raise ScenarioError(f"{where}: {key}: unknown parameter {v!r}; allowed: {', '.join(fields)}")
    return list(value)


def _range(value: dict, key: str, declared: SearchRange | None, integer: bool, where: str) -> SearchRange:
    unknown = [k for k in value if k not in _RANGE_KEYS]
    if unknown:
        raise ScenarioError(f"{where}: {key}: unknown key {unknown[0]!r} of a range; allowed: "
                            f"{', '.join(_RANGE_KEYS)}")
    for k in ("low", "high"):
        if k not in value and declared is None:
            raise ScenarioError(f"{where}: {key}: the parameter declares no search range; give low and high")
        v = value.get(k)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise ScenarioError(f"{where}: {key}.{k} = {v!r}: must be a number")
        if v is not None and integer and not isinstance(v, int):
            raise ScenarioError(f"{where}: {key}.{k} = {v!r}: {key} is an integer parameter; give an integer")
    if "log" in value and not isinstance(value["log"], bool):
        raise ScenarioError(f"{where}: {key}.log = {value['log']!r}: must be true or false")
    low = float(value.get("low", declared.low if declared else 0.0))
    high = float(value.get("high", declared.high if declared else 0.0))
    log = bool(value.get("log", declared.log if declared else False))
    try:
        return SearchRange(low, high, log, integer)
    except ValueError as exc:
        raise ScenarioError(f"{where}: {key}: {exc}") from None


def build_space(spec: ControllerSpec, table: Mapping[str, Any] | None, n_joints: int, where: str,
                setups: Sequence[tuple[int, float, int]] = ()) -> SearchSpace:
    """The search space of ``spec`` (a controller of the suite, with its parameters) changed by its
    ``[tune.<controller>]`` table.

    Parameters
    ----------
    spec : ControllerSpec
    table : mapping or None
        The ``[tune.<controller>]`` table (None: the declared ranges as they are).
    n_joints : int
        Joints of the training scenarios' arm (for ``per_joint``).
    where : str
        Prefix of messages, e.g. ``"suite.toml: [tune.composite]"``.
    setups : sequence of (joints, control period, control steps)
        The training scenarios' setups: fixed values are checked against each
        (:meth:`Controller.check_setup`), so that none is written to tuned.toml that reset would refuse.

    Raises
    ------
    ScenarioError
        An unknown key, a bad range or list, a fixed value the controller rejects, or nothing to search.
    """
    table = dict(table or {})
    Params = resolve_controller(spec.target).Params
    hints = get_type_hints(Params)
    fields = [f.name for f in dataclasses.fields(Params) if f.init]
    declared = search_space(Params)
    alternatives = conditional_ranges(Params)
    raw_exclude = table.pop("exclude", [])
    nested_exclude = [v for v in raw_exclude if isinstance(v, str) and "." in v] if isinstance(raw_exclude, list) else []
    exclude = _names([v for v in raw_exclude if v not in nested_exclude] if isinstance(raw_exclude, list)
                     else raw_exclude, "exclude", where, fields)
    per_joint = _names(table.pop("per_joint", []), "per_joint", where, fields)
    ranges: dict[str, SearchRange] = dict(declared)
    fixed: dict[str, Any] = {}
    for key, value in table.items():
        if key not in fields:
            raise ScenarioError(f"{where}: unknown parameter {key!r}; allowed: {', '.join(fields)} "
                                f"(and {', '.join(RESERVED_KEYS)})")
        numeric = _accepts(hints[key], float) or _accepts(hints[key], int)
        if isinstance(value, dict) and _accepts(hints[key], dict):
            fixed[key] = value                # a table field (a wrapped controller's parameters): fixed
        elif isinstance(value, dict):
            if not numeric:
                raise ScenarioError(f"{where}: {key}: not a numeric parameter; it cannot be searched "
                                    "(fix a value instead)")
            integer = _accepts(hints[key], int) and not _accepts(hints[key], float)
            ranges[key] = _range(value, key, declared.get(key) or alternatives.get(key, (None,))[0], integer, where)
        elif value is False and not _accepts(hints[key], bool):
            exclude.append(key)
        else:
            fixed[key] = value
    try:    # the values every trial starts from: the suite's and the table's fixed ones
        ctrl, rejected = make_controller(spec.target, {**spec.param_dict, **fixed}), None
    except FlexbenchError as exc:
        ctrl, rejected = None, exc
    current = ctrl.params if ctrl is not None else None
    # A given alternative (a value, or a range of the table) is searched in place of the fields it
    # replaces (controllers.base.tunable_if_given), unless the table names those itself.
    for key, (rng, replaces) in alternatives.items():
        if key in ranges or (current is not None and getattr(current, key) is not None):
            for other in replaces:
                if other not in table and other not in exclude:
                    ranges.pop(other, None)
            if key not in fixed:
                ranges.setdefault(key, rng)
    for key in exclude:
        if key not in ranges:
            raise ScenarioError(f"{where}: {key} is not searched (it has no range), so it cannot be excluded")
        ranges.pop(key)
    for key in fixed:
        ranges.pop(key, None)
    for key in per_joint:
        if key not in ranges:
            raise ScenarioError(f"{where}: per_joint: {key} is not searched (fixed, excluded or without a range)")
        if not _accepts(hints[key], tuple):
            raise ScenarioError(f"{where}: per_joint: {key} takes one value, not one per joint")
    if fixed:
        try:
            if rejected is not None:
                raise rejected
            for n, dt, steps in setups:
                ctrl.check_setup(n, dt, steps)
        except FlexbenchError as exc:
            raise ScenarioError(f"{where}: a fixed value is rejected: {exc}") from None
    dims = []
    for key in fields:
        if key not in ranges:
            continue
        if key in per_joint:
            dims += [Dimension(f"{key}[{j + 1}]", key, j, ranges[key]) for j in range(n_joints)]
        else:
            dims.append(Dimension(key, key, None, ranges[key]))
    # Every parameter is searched, a wrapped controller's too (its declared ranges), unless its table
    # is fixed here or its fields are excluded by name (exclude = ["inner_params.kp"]).
    for table_key, inner in (wrapped_tables(current) if current is not None else {}).items():
        if table_key in fixed:
            continue
        for sub, rng in search_space(resolve_controller(inner).Params).items():
            name = f"{table_key}.{sub}"
            if name not in nested_exclude:
                dims.append(Dimension(name, name, None, rng))
    if not dims:
        raise ScenarioError(f"{where}: controller {spec.name!r} has nothing to search (its Params declare no "
                            "search range, or all are fixed or excluded); give a range, e.g. kp = { low = 1, "
                            "high = 100 }")
    frozen = ControllerSpec("", fixed).params
    return SearchSpace(spec.name, spec.target, spec.params, frozen, tuple(dims))
