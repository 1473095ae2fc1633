"""Rerun recordings of benchmark episodes: time series, estimates and an animated 3D arm in one ``.rrd``.

This is the only module of the package that imports :mod:`rerun`. :func:`write_recording` turns a
list of finished :class:`~flexbench.harness.Episode` objects into one ``.rrd`` file (written
atomically, with a default blueprint) and :func:`open_viewer` opens such a file in the native
Rerun viewer when a display is available.

Entity layout (``{ep}`` is ``/{scenario}/{controller}/seed{seed}``; names are sanitized, see
:func:`entity_part`):

- ``/{scenario}``: static ``ViewCoordinates.RIGHT_HAND_Z_UP`` (the world's up axis is +z).
- ``/{scenario}/summary``: static markdown table of the scenario's episodes and their metrics.
- ``{ep}/summary``: static markdown with the status, message and metrics of the episode.
- ``{ep}/theta``, ``{ep}/theta_d``: link angle and desired link angle (rad), one series per joint.
- ``{ep}/e``: tracking error ``theta - theta_d`` (rad).
- ``{ep}/tau``: applied motor torque (N m).
- ``{ep}/phi``: motor angle (rad).
- ``{ep}/spring_torque``: ``K (phi - theta)`` (N m).
- ``{ep}/y``: the measurements given to the controller, one series per label (rad, rad/s).
- ``{ep}/telemetry/{name}``: each telemetry signal of the controller (the controller's units).
- ``{ep}/estimate/theta_hat``, ``..._upper``, ``..._lower``: estimated link angle and its ±2σ band
  (rad), when the telemetry has ``theta_hat`` and ``P_diag``.
- ``{ep}/estimate/xi_hat``, ``..._upper``, ``..._lower``: the same for ``xi_hat`` when ``P_diag``
  has 4n entries (σ² from ``P_diag[:, 2n:3n]``).
- ``{ep}/arm``: static offset (m) of this arm in the scenario's 3D scene, along +y.
- ``{ep}/arm/{body}``: world pose of a body over time (``Transform3D``, at ``arm_rate_hz``).
- ``{ep}/arm/{body}/{geom}``: static geometry in the body frame (capsule, cylinder, sphere, box).
- ``{ep}/arm/label``: static point labelled with the controller and seed, above the arm's base.

Each series of an entity is named after its component and episode, e.g. ``theta2 (slow s1)``,
so that the legend of a view that overlays several controllers stays readable. The reference
``theta_d`` is the same for every episode of a scenario: the blueprint's "theta and theta_d" view
shows it once (from the longest episode), though each episode records it.

All time series are on the duration timeline ``sim_time`` (s, stored as integer ns, rounded to
the nearest ns) and are sent in one ``send_columns`` call per entity. ``decimate`` only thins what
is *recorded*: the metrics shown in the summaries come from :class:`~flexbench.harness.Episode` and
were computed from the full-rate data.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .errors import OutputError

if TYPE_CHECKING:
    from .arm import ArmModel
    from .harness import Episode

__all__ = ["write_recording", "open_viewer", "entity_part", "episode_path", "TIMELINE", "SUMMARY_DECIMATE"]

#: Name of the (duration) timeline every time series is logged on.
TIMELINE = "sim_time"
#: Decimation of the ``e`` series of episodes that get only a compact summary (``full_series`` False).
SUMMARY_DECIMATE = 50
#: At most this many rows in a scenario's summary table.
_SUMMARY_ROWS = 500

_APP_ID = "flexbench"
_UNSAFE = re.compile(r"[^A-Za-z0-9_.\-]")
# tab10: one colour per controller of a scenario.
_PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
], dtype=float)
_REFERENCE_GRAY = (60, 60, 60, 255)

_GEOM = mujoco.mjtGeom


# --------------------------------------------------------------------------------------------------
# Names
# --------------------------------------------------------------------------------------------------


def entity_part(name: object) -> str:
    """``name`` as one Rerun entity-path part: characters other than ``A-Z a-z 0-9 _ . -`` become ``_``.

    Parameters
    ----------
    name : object
        Scenario, controller, body or signal name (converted with ``str``).

    Returns
    -------
    str
        A non-empty part that Rerun accepts without escaping (``"."`` and ``".."`` become ``"_"``
        and ``"__"``).
    """
    s = _UNSAFE.sub("_", str(name))
    if s == "" or set(s) == {"."}:
        s = "_" * max(1, len(s))
    return s


def episode_path(scenario: str, controller: str, seed: int) -> str:
    """Entity path of an episode, ``/{scenario}/{controller}/seed{seed}`` with sanitized parts.

    Two different names that sanitize to the same part get distinct paths inside
    :func:`write_recording` (a ``_2``, ``_3`` ... suffix); this function gives the plain form.
    """
    return f"/{entity_part(scenario)}/{entity_part(controller)}/seed{entity_part(seed)}"


class _Namer:
    """Sanitized, collision-free entity parts for raw names within one parent."""

    def __init__(self) -> None:
        self._by_raw: dict[object, str] = {}
        self._used: set[str] = set()

    def __call__(self, raw: object, *, unique: bool = False) -> str:
        if not unique and raw in self._by_raw:
            return self._by_raw[raw]
        base = entity_part(raw)
        part, k = base, 1
        while part in self._used:
            k += 1
            part = f"{base}_{k}"
        self._used.add(part)
        if raw not in self._by_raw:
            self._by_raw[raw] = part
        return part


# --------------------------------------------------------------------------------------------------
# Layout of one recording
# --------------------------------------------------------------------------------------------------


@dataclass
class _Entry:
    episode: Episode
    path: str            # /{scenario}/{controller}/seed{seed}
    full: bool
    color: np.ndarray    # RGB of the controller, float 0..255
    label: str           # "{controller} s{seed}"
    slot: int = -1       # position of the 3D arm (full episodes with samples only)


@dataclass
class _ScenarioLayout:
    name: str
    root: str
    entries: list[_Entry] = field(default_factory=list)
    arm: ArmModel | None = None
    reach: float = 1.0
    spacing: float = 1.5


def _plan(episodes: Sequence[Episode], arms: Mapping[str, ArmModel],
          full_series: Callable[[Episode], bool] | None, spacing: float) -> list[_ScenarioLayout]:
    scen_names = _Namer()
    layouts: dict[str, _ScenarioLayout] = {}
    ctrl_names: dict[str, _Namer] = {}
    seed_names: dict[tuple[str, str], _Namer] = {}
    ctrl_index: dict[str, dict[str, int]] = {}
    for ep in episodes:
        sc = layouts.get(ep.scenario)
        if sc is None:
            sc = layouts[ep.scenario] = _ScenarioLayout(ep.scenario, "/" + scen_names(ep.scenario),
                                                        spacing=spacing)
            ctrl_names[ep.scenario] = _Namer()
            ctrl_index[ep.scenario] = {}
        ctrl = ctrl_names[ep.scenario](ep.controller)
        seeds = seed_names.setdefault((ep.scenario, ctrl), _Namer())
        seed = seeds(f"seed{ep.seed}", unique=True)   # a repeated episode gets seed1_2
        ci = ctrl_index[ep.scenario].setdefault(ep.controller, len(ctrl_index[ep.scenario]))
        full = True if full_series is None else bool(full_series(ep))
        sc.entries.append(_Entry(ep, f"{sc.root}/{ctrl}/{seed}", full,
                                 _PALETTE[ci % len(_PALETTE)], f"{ep.controller} s{ep.seed}"))
    for sc in layouts.values():
        needs_arm = [en for en in sc.entries if en.full and len(en.episode.t) > 0]
        if not needs_arm:
            continue
        if sc.name not in arms:
            raise ValueError(f"write_recording: no ArmModel for scenario {sc.name!r} in `arms` "
                             f"(given: {', '.join(map(repr, arms)) or 'none'})")
        sc.arm = arms[sc.name]
        nq = sc.arm.model.nq
        for en in needs_arm:
            if en.episode.qpos.ndim != 2 or en.episode.qpos.shape[1] != nq:
                raise ValueError(f"write_recording: episode {en.label} of scenario {sc.name!r} has qpos of "
                                 f"shape {en.episode.qpos.shape}, but the scenario's arm has nq={nq}")
        sc.reach = _reach(sc.arm)
        # Slot = order of (controller first appearance, then episode order): with one full seed per
        # controller the slot is the controller's index in the scenario.
        order = sorted(needs_arm, key=lambda en: ctrl_index[sc.name][en.episode.controller])
        for slot, en in enumerate(order):
            en.slot = slot
    return list(layouts.values())


def _reach(arm: ArmModel) -> float:
    """Largest distance (m) of any geometry from the world origin at ``qpos0``."""
    m = arm.model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    if m.ngeom == 0:
        return 1.0
    r = np.linalg.norm(d.geom_xpos, axis=1) + m.geom_rbound
    r = r[np.isfinite(r)]
    return float(r.max()) if r.size and r.max() > 0 else 1.0


# --------------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------------


def _recording_id(suite: str) -> str:
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"flexbench:suite:{suite}"))


def write_recording(path: str | Path, suite: str, episodes: Sequence[Episode], arms: Mapping[str, ArmModel],
                    *, decimate: int = 1, arm_rate_hz: float = 50.0,
                    full_series: Callable[[Episode], bool] | None = None, arm_spacing: float = 1.5) -> Path:
    """Write the episodes of a suite to one Rerun ``.rrd`` file with a default blueprint.

    Parameters
    ----------
    path : str or Path
        Output file (conventionally ``*.rrd``). Missing parent directories are created. The file is
        written to a temporary file in the same directory and moved into place with ``os.replace``:
        readers never see a half-written recording, and on failure nothing is left behind.
    suite : str
        Name of the suite; the recording id is derived from it (same suite, same id).
    episodes : sequence of Episode
        The episodes to record. Empty episodes (0 samples, e.g. status ``error``) get only their
        summary.
    arms : mapping of str to ArmModel
        Scenario name -> the plant arm of that scenario (geometry and forward kinematics for the
        3D view). Needed for every scenario that has an episode with full series and samples.
    decimate : int, optional
        Record every ``decimate``-th control sample of the time series (default 1: all). The
        metrics in the summaries are computed from the full data, not from the recording.
    arm_rate_hz : float, optional
        Rate (Hz) of the recorded arm poses (default 50). Poses are taken every
        ``max(1, round(1 / (arm_rate_hz * dt)))`` samples of the episode.
    full_series : callable, optional
        ``full_series(episode) -> bool``; for episodes where it returns False only a compact summary
        is recorded: the ``e`` series decimated by :data:`SUMMARY_DECIMATE` (×50, on top of
        ``decimate``) and the ``summary`` text, no 3D arm and no other series. Default: everything
        for every episode.
    arm_spacing : float, optional
        Distance between neighbouring arms of one scenario in the 3D view, along +y, in units of
        the arm's reach (default 1.5). The k-th arm of a scenario (in order of the controllers'
        first appearance, then of the episodes) sits at ``y = arm_spacing * reach * k`` (m).

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    OutputError
        If the file or its directory cannot be written.
    ValueError
        For bad arguments (``decimate < 1``, ``arm_rate_hz <= 0``, a scenario without an arm, an
        episode whose ``qpos`` does not fit the scenario's arm).
    """
    if int(decimate) != decimate or decimate < 1:
        raise ValueError(f"write_recording: decimate={decimate!r} must be an integer >= 1")
    if not (arm_rate_hz > 0 and math.isfinite(arm_rate_hz)):
        raise ValueError(f"write_recording: arm_rate_hz={arm_rate_hz!r} must be a finite number > 0")
    if not (arm_spacing >= 0 and math.isfinite(arm_spacing)):
        raise ValueError(f"write_recording: arm_spacing={arm_spacing!r} must be a finite number >= 0")
    decimate = int(decimate)
    path = Path(path)
    layouts = _plan(episodes, arms, full_series, float(arm_spacing))
    blueprint = _blueprint(layouts)

    rec: rr.RecordingStream | None = rr.RecordingStream(_APP_ID, recording_id=_recording_id(suite))
    if not rr.is_enabled(rec):
        raise OutputError(f"{path}: Rerun logging is disabled (RERUN=off in the environment); "
                          "unset RERUN to write recordings")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the recording: {exc.strerror or exc}") from None
    tmp = Path(tmp_name)
    try:
        rec.save(tmp, default_blueprint=blueprint)
        rec.send_recording_name(suite)
        for sc in layouts:
            _log_scenario(rec, sc, decimate, arm_rate_hz)
        rec.disconnect()
        rec = None
        if tmp.stat().st_size == 0:
            raise OutputError(f"{path}: Rerun wrote an empty file")
        os.replace(tmp, path)
    except OSError as exc:
        _discard(rec, tmp)
        if isinstance(exc, OutputError):
            raise
        raise OutputError(f"{path}: cannot write the recording: {exc.strerror or exc}") from None
    except BaseException:
        _discard(rec, tmp)
        raise
    return path


def _discard(rec: rr.RecordingStream | None, tmp: Path) -> None:
    if rec is not None:
        try:
            rec.disconnect()
        except Exception:  # noqa: BLE001  (already failing; the temp file goes anyway)
            pass
    tmp.unlink(missing_ok=True)


def _log_scenario(rec: rr.RecordingStream, sc: _ScenarioLayout, decimate: int, arm_rate_hz: float) -> None:
    rec.log(sc.root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, strict=True)
    rec.log(f"{sc.root}/summary", rr.TextDocument(_scenario_markdown(sc), media_type="text/markdown"),
            static=True, strict=True)
    geometry = _geometry(sc.arm) if sc.arm is not None else None
    for en in sc.entries:
        _log_episode(rec, sc, en, decimate, arm_rate_hz, geometry)


def _time_column(t: np.ndarray) -> rr.TimeColumn:
    # rerun converts float seconds by truncation (t * 1e9 -> int); round to the nearest ns instead.
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def _shade(rgb: np.ndarray, j: int, n: int, alpha: int = 255) -> tuple[int, int, int, int]:
    """Controller colour, lighter for higher joint indices."""
    f = 0.55 * j / max(1, n - 1) if n > 1 else 0.0
    c = rgb + (255.0 - rgb) * f
    return (int(c[0]), int(c[1]), int(c[2]), alpha)


def _series(rec: rr.RecordingStream, path: str, tcol: rr.TimeColumn, values: np.ndarray, names: list[str],
            colors: list[tuple[int, int, int, int]], width: float = 1.5) -> None:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    rec.log(path, rr.SeriesLines(names=names, colors=colors, widths=[width] * len(names)),
            static=True, strict=True)
    rec.send_columns(path, indexes=[tcol], columns=rr.Scalars.columns(scalars=values), strict=True)


def _log_episode(rec: rr.RecordingStream, sc: _ScenarioLayout, en: _Entry, decimate: int,
                 arm_rate_hz: float, geometry: list | None) -> None:
    ep = en.episode
    base = en.path
    rec.log(f"{base}/summary", rr.TextDocument(_episode_markdown(ep, en.full), media_type="text/markdown"),
            static=True, strict=True)
    m = len(ep.t)
    if m == 0:
        return
    n = ep.theta.shape[1] if ep.theta.ndim == 2 else 1
    joint_colors = [_shade(en.color, j, n) for j in range(n)]

    def names(stem: str, width: int) -> list[str]:
        return [f"{stem}{j + 1} ({en.label})" for j in range(width)]

    def colors(width: int, alpha: int = 255) -> list[tuple[int, int, int, int]]:
        return [_shade(en.color, j, width, alpha) for j in range(width)]

    if not en.full:
        k = decimate * SUMMARY_DECIMATE
        _series(rec, f"{base}/e", _time_column(ep.t[::k]), ep.e[::k], names("e", n), joint_colors, 1.0)
        return

    sl = slice(None, None, decimate)
    tcol = _time_column(ep.t[sl])
    _series(rec, f"{base}/theta", tcol, ep.theta[sl], names("theta", n), joint_colors)
    _series(rec, f"{base}/theta_d", tcol, ep.theta_d[sl], [f"theta_d{j + 1} (reference)" for j in range(n)],
            [_REFERENCE_GRAY] * n, 1.0)
    _series(rec, f"{base}/e", tcol, ep.e[sl], names("e", n), joint_colors)
    _series(rec, f"{base}/tau", tcol, ep.tau[sl], names("tau", n), joint_colors)
    _series(rec, f"{base}/phi", tcol, ep.phi[sl], names("phi", n), joint_colors)
    _series(rec, f"{base}/spring_torque", tcol, ep.spring_torque[sl], names("spring_torque", n), joint_colors)
    if ep.y.ndim == 2 and ep.y.shape[1] > 0:
        ny = ep.y.shape[1]
        labels = list(ep.y_labels) if len(ep.y_labels) == ny else [f"y{j + 1}" for j in range(ny)]
        _series(rec, f"{base}/y", tcol, ep.y[sl], [f"{lb} ({en.label})" for lb in labels], colors(ny))
    tel_names = _Namer()
    for name, arr in ep.telemetry.items():
        arr = np.asarray(arr)
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.shape[0] != m or arr.shape[1] == 0:
            continue
        w = arr.shape[1]
        _series(rec, f"{base}/telemetry/{tel_names(name)}", tcol, arr[sl], names(name, w), colors(w))
    _log_estimates(rec, en, n, sl, tcol)
    if sc.arm is not None and geometry is not None:
        _log_arm(rec, sc, en, arm_rate_hz, geometry)


def _log_estimates(rec: rr.RecordingStream, en: _Entry, n: int, sl: slice, tcol: rr.TimeColumn) -> None:
    ep = en.episode
    tel = ep.telemetry
    P = tel.get("P_diag")
    if P is None or "theta_hat" not in tel:
        return
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[0] != len(ep.t):
        return
    pairs = []
    if P.shape[1] >= n and np.shape(tel["theta_hat"]) == (len(ep.t), n):
        pairs.append(("theta_hat", np.asarray(tel["theta_hat"], dtype=float), P[:, :n]))
    if "xi_hat" in tel and P.shape[1] == 4 * n and np.shape(tel["xi_hat"]) == (len(ep.t), n):
        pairs.append(("xi_hat", np.asarray(tel["xi_hat"], dtype=float), P[:, 2 * n:3 * n]))
    for name, x, var in pairs:
        two_sigma = 2.0 * np.sqrt(np.maximum(var, 0.0))
        x = x[sl]
        two_sigma = two_sigma[sl]
        full = [_shade(en.color, j, n) for j in range(n)]
        faint = [_shade(en.color, j, n, 140) for j in range(n)]
        stem = en.label
        _series(rec, f"{en.path}/estimate/{name}", tcol, x, [f"{name}{j + 1} ({stem})" for j in range(n)], full)
        _series(rec, f"{en.path}/estimate/{name}_upper", tcol, x + two_sigma,
                [f"{name}{j + 1} +2σ ({stem})" for j in range(n)], faint, 0.75)
        _series(rec, f"{en.path}/estimate/{name}_lower", tcol, x - two_sigma,
                [f"{name}{j + 1} -2σ ({stem})" for j in range(n)], faint, 0.75)


# --------------------------------------------------------------------------------------------------
# The 3D arm
# --------------------------------------------------------------------------------------------------


def _xyzw(q: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion(s) (w, x, y, z) -> Rerun order (x, y, z, w)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., :1]], axis=-1)


def _geometry(arm: ArmModel) -> list[tuple[int, str, list[tuple[str, object]]]]:
    """Per body that carries geoms: (body id, entity part, [(geom part, archetype)]).

    Geometry is in the body frame. MuJoCo compiles a ``fromto`` capsule/cylinder into a centred
    geom along its local z with half-length ``size[1]``; Rerun's capsule runs from its origin to
    ``+length`` along z, so it is shifted by ``-size[1]`` along the geom's z. Body 0 (the world)
    gets id 0 and no transform.
    """
    m = arm.model
    bodies = _Namer()
    bodies._used.add("label")   # {ep}/arm/label is the arm's text label
    out: dict[int, tuple[str, list]] = {}
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        gtype = int(m.geom_type[g])
        size, pos, quat = m.geom_size[g], m.geom_pos[g], m.geom_quat[g]
        rgba = np.clip(m.geom_rgba[g] * 255, 0, 255).astype(int)
        color = [tuple(int(c) for c in rgba)]
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, quat)
        R = R.reshape(3, 3)
        qx = [_xyzw(quat)]
        if gtype == _GEOM.mjGEOM_CAPSULE:
            arch = rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[pos - R[:, 2] * size[1]],
                                 quaternions=qx, colors=color, fill_mode="solid")
        elif gtype == _GEOM.mjGEOM_CYLINDER:
            arch = rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=[pos], quaternions=qx,
                                  colors=color, fill_mode="solid")
        elif gtype == _GEOM.mjGEOM_SPHERE:
            arch = rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], centers=[pos], colors=color, fill_mode="solid")
        elif gtype == _GEOM.mjGEOM_ELLIPSOID:
            arch = rr.Ellipsoids3D(half_sizes=[size], centers=[pos], quaternions=qx, colors=color,
                                   fill_mode="solid")
        elif gtype == _GEOM.mjGEOM_BOX:
            arch = rr.Boxes3D(half_sizes=[size], centers=[pos], quaternions=qx, colors=color, fill_mode="solid")
        else:  # planes, meshes, height fields: not drawn
            continue
        if b not in out:
            raw = m.body(b).name or f"body{b}"
            out[b] = (bodies("world" if b == 0 else raw), [])
        geoms = out[b][1]
        geoms.append((entity_part(m.geom(g).name or f"geom{g}"), arch))
    result = []
    for b, (part, geoms) in out.items():
        used = _Namer()
        result.append((b, part, [(used(gp, unique=True), a) for gp, a in geoms]))
    return result


def _log_arm(rec: rr.RecordingStream, sc: _ScenarioLayout, en: _Entry, arm_rate_hz: float,
             geometry: list) -> None:
    ep = en.episode
    m = sc.arm.model
    root = f"{en.path}/arm"
    offset = [0.0, sc.spacing * sc.reach * en.slot, 0.0]
    rec.log(root, rr.Transform3D(translation=offset), static=True, strict=True)
    rec.log(f"{root}/label", rr.Points3D([[0.0, 0.0, 0.15 * sc.reach]], radii=[0.01 * sc.reach],
                                        labels=[en.label], colors=[_shade(en.color, 0, 1)], show_labels=True),
            static=True, strict=True)
    for _b, part, geoms in geometry:
        for gpart, arch in geoms:
            rec.log(f"{root}/{part}/{gpart}", arch, static=True, strict=True)
    dt = ep.dt if ep.dt > 0 else (float(np.median(np.diff(ep.t))) if len(ep.t) > 1 else 1.0)
    stride = max(1, int(round(1.0 / (arm_rate_hz * dt))))
    idx = np.arange(0, len(ep.t), stride)
    qpos = ep.qpos[idx]
    idx = idx[np.all(np.isfinite(qpos), axis=1)]   # a diverged plant's last states are not drawn
    if idx.size == 0:
        return
    bodies = [b for b, _, _ in geometry if b != 0]
    d = mujoco.MjData(m)
    pos = np.empty((idx.size, len(bodies), 3))
    quat = np.empty((idx.size, len(bodies), 4))
    for k, i in enumerate(idx):
        d.qpos[:] = ep.qpos[i]
        mujoco.mj_kinematics(m, d)
        pos[k] = d.xpos[bodies]
        quat[k] = d.xquat[bodies]
    tcol = _time_column(ep.t[idx])
    for j, (_b, part, _geoms) in enumerate(g for g in geometry if g[0] != 0):
        rec.send_columns(f"{root}/{part}", indexes=[tcol],
                         columns=rr.Transform3D.columns(translation=pos[:, j], quaternion=_xyzw(quat[:, j])),
                         strict=True)


# --------------------------------------------------------------------------------------------------
# Text
# --------------------------------------------------------------------------------------------------


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _md(s: object) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def _episode_markdown(ep: Episode, full: bool) -> str:
    lines = [f"# {_md(ep.controller)}, seed {ep.seed}", "",
             f"scenario **{_md(ep.scenario)}**, status **{_md(ep.status)}**"
             + (f": {_md(ep.message)}" if ep.message else ""), "",
             f"{len(ep.t)} samples, dt = {ep.dt:g} s, t_end = {ep.t_end:g} s, motion ends at {ep.t_motion_end:g} s",
             ""]
    if not full:
        lines += [f"Compact summary: only the tracking error e, decimated ×{SUMMARY_DECIMATE}, is recorded.", ""]
    lines += ["| metric | value |", "| --- | --- |"]
    lines += [f"| {_md(k)} | {_fmt(v)} |" for k, v in ep.metrics.items()]
    lines += ["", "Metrics are computed from the full-rate episode data, not from the (decimated) recording."]
    return "\n".join(lines)


def _scenario_markdown(sc: _ScenarioLayout) -> str:
    keys: list[str] = []
    for en in sc.entries:
        keys += [k for k in en.episode.metrics if k not in keys]
    lines = [f"# {_md(sc.name)}", "", f"{len(sc.entries)} episodes. Metrics are computed from the full-rate "
             "data, not from the (decimated) recording.", "",
             "| controller | seed | status | " + " | ".join(map(_md, keys)) + " |",
             "| --- | --- | --- | " + " | ".join("---" for _ in keys) + " |"]
    for en in sc.entries[:_SUMMARY_ROWS]:
        ep = en.episode
        vals = [_fmt(ep.metrics[k]) if k in ep.metrics else "" for k in keys]
        lines.append(f"| {_md(ep.controller)} | {ep.seed} | {_md(ep.status)} | " + " | ".join(vals) + " |")
    if len(sc.entries) > _SUMMARY_ROWS:
        lines += ["", f"... and {len(sc.entries) - _SUMMARY_ROWS} more episodes."]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# Blueprint
# --------------------------------------------------------------------------------------------------


def _blueprint(layouts: list[_ScenarioLayout]) -> rrb.Blueprint:
    """One tab per scenario: 3D arms + summary on the left, controller comparisons on the right.

    Rerun's view queries accept ``/**`` only as a suffix, so each view lists its entities
    explicitly (``+ /scenario/controller/seedN/theta`` ...), all with the scenario root as origin.
    """
    tabs = []
    for sc in layouts:
        full = [en for en in sc.entries if en.full and len(en.episode.t) > 0]
        with_samples = [en for en in sc.entries if len(en.episode.t) > 0]
        ref = max(full, key=lambda en: len(en.episode.t), default=None)   # theta_d is the same for all
        theta = [f"+ {en.path}/theta" for en in full] + ([f"+ {ref.path}/theta_d"] if ref else [])
        estimates = [f"+ {en.path}/estimate/**" for en in full if _has_estimates(en.episode)]
        queries = [("theta and theta_d", theta),
                   ("tracking error e", [f"+ {en.path}/e" for en in with_samples]),
                   ("motor torque tau", [f"+ {en.path}/tau" for en in full]),
                   ("estimates ±2σ", estimates)]
        views = [rrb.TimeSeriesView(name=name, origin=sc.root, contents=contents)
                 for name, contents in queries if contents or name == "tracking error e"]
        left = [rrb.TextDocumentView(name="summary", origin=f"{sc.root}/summary")]
        arm_views = [f"+ {en.path}/arm/**" for en in sc.entries if en.slot >= 0]
        if arm_views:
            left.insert(0, rrb.Spatial3DView(name="arms", origin=sc.root, contents=arm_views,
                                             eye_controls=_eye(sc, len(arm_views))))
        tabs.append(rrb.Horizontal(
            rrb.Vertical(*left, row_shares=[3, 1] if len(left) == 2 else None),
            rrb.Vertical(*views),
            column_shares=[1, 1], name=sc.name))
    root = rrb.Tabs(*tabs) if tabs else rrb.Vertical()
    return rrb.Blueprint(root, collapse_panels=True)


def _eye(sc: _ScenarioLayout, n_arms: int) -> rrb.EyeControls3D:
    """An oblique camera (from +x, -y, above) that shows all arms of the scenario side by side."""
    R = sc.reach
    width = sc.spacing * R * (n_arms - 1) + 2 * R
    target = np.array([0.0, 0.5 * sc.spacing * R * (n_arms - 1), 0.0])
    direction = np.array([0.9, -1.0, 0.45])
    position = target + 0.9 * max(width, 2.5 * R) * direction / np.linalg.norm(direction)
    return rrb.EyeControls3D(position=position, look_target=target, eye_up=[0.0, 0.0, 1.0])


def _has_estimates(ep: Episode) -> bool:
    return "theta_hat" in ep.telemetry and "P_diag" in ep.telemetry


# --------------------------------------------------------------------------------------------------
# Viewer
# --------------------------------------------------------------------------------------------------


def _rerun_command() -> list[str]:
    exe = Path(sys.executable).parent / "rerun"
    if exe.is_file() and os.access(exe, os.X_OK):
        return [str(exe)]
    found = shutil.which("rerun")
    return [found] if found else [sys.executable, "-m", "rerun"]


def open_viewer(path: str | Path) -> str:
    """Open a recording in the native Rerun viewer, without blocking, if a display is available.

    Parameters
    ----------
    path : str or Path
        An ``.rrd`` file, or a directory whose ``*.rrd`` files are all opened.

    Returns
    -------
    str
        A one-line message: that the viewer was started (with its pid), or, when neither
        ``DISPLAY`` nor ``WAYLAND_DISPLAY`` is set, ``"no display available: open <file> with
        `rerun <file>` on a machine with a screen (the file is kept)"``.

    Raises
    ------
    OutputError
        If ``path`` does not exist, a directory holds no ``.rrd`` file, or the viewer cannot be
        started.
    """
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.rrd"))
        if not files:
            raise OutputError(f"{p}: no .rrd recording in this directory")
    elif p.is_file():
        files = [p]
    else:
        raise OutputError(f"{p}: recording not found")
    shown = " ".join(str(f) for f in files)
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return (f"no display available: open {shown} with `rerun {shown}` on a machine with a screen "
                "(the file is kept)")
    cmd = _rerun_command() + [str(f) for f in files]
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
    except OSError as exc:
        raise OutputError(f"cannot start the Rerun viewer ({cmd[0]}): {exc.strerror or exc}") from None
    return f"opened {shown} in the Rerun viewer (pid {proc.pid})"
