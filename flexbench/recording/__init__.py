"""Rerun recordings of benchmark episodes: time series per joint, estimates and the arms' side view in one ``.rrd``.

This package is the only part of flexbench that imports :mod:`rerun`. :func:`write_recording` turns
a list of finished :class:`~flexbench.episode.Episode` objects into one ``.rrd`` file (written
atomically, with a default blueprint) and :func:`open_viewer` opens such a file in the native
Rerun viewer when a display is available.

Modules: :mod:`.names` (entity-path parts), :mod:`.layout` (what is recorded where, labels,
colours, which controllers the plots hide; no rerun), :mod:`.kinematics` (the arm as a polyline in
the x–z plane), :mod:`.text` (markdown summaries), :mod:`.log` (batched logging),
:mod:`.blueprint` (the default view), :mod:`.write` and :mod:`.viewer`.

Entity layout (``{ep}`` is ``/{scenario}/{controller}/seed{seed}``, ``{i}`` a joint from 1; names
are sanitized, see :func:`entity_part`):

- ``/{scenario}/summary``: static markdown table of the scenario's episodes: status, whether the
  plots show them, errors (mrad), peak torque and the share of time at the torque limit.
- ``/{scenario}/reference/joint{i}/theta_d``: desired link angle (rad), the same for every episode
  of a scenario (from its longest fully recorded episode).
- ``/{scenario}/reference/side``: the desired pose as a line strip in the x–z plane (m), from the
  forward kinematics of ``theta_d``, in :data:`flexbench.style.REFERENCE_COLOR`.
- ``/{scenario}/limits/joint{i}/tau``: ``+limit`` and ``-limit`` of motor ``i`` (N m,
  ``ArmModel.torque_limit``), when finite.
- ``/{scenario}/key``: static labelled points, the colour key of the side view.
- ``{ep}/summary``: static markdown with the status, message and metrics of the episode.
- ``{ep}/joint{i}/theta`` (rad), ``e`` = ``theta - theta_d`` (**mrad**), ``tau`` (N m), ``phi``
  (rad), ``spring_torque`` = ``K (phi - theta)`` (N m): one series each.
- ``{ep}/joint{i}/theta_hat_error``: ``theta_hat - theta`` and ``±2σ`` of the filter's covariance
  (mrad, three series), when the telemetry has ``theta_hat`` and ``P_diag``.
- ``{ep}/joint{i}/xi_hat``: ``xi_hat`` and ``xi_hat ± 2σ`` (rad/s², three series), when
  ``P_diag`` has 4n entries (σ² from ``P_diag[:, 2n:3n]``).
- ``{ep}/y``: the measurements given to the controller, one series per label (rad, rad/s).
- ``{ep}/telemetry/{name}``: each telemetry signal of the controller (the controller's units).
- ``{ep}/side``: the arm as a line strip base → joints → tip (x, z in m) at ``arm_rate_hz``.

Every series of an episode is named by its label: the controller, with `` s{seed}`` only when the
scenario records several seeds of that controller; all its lines have the controller's colour
(:func:`flexbench.style.controller_colors` over the recording, as in the report's figures). The series of a controller
that fails (:class:`ViewOptions`) carry ``visible_series = False`` (the torque: a faint colour), so
the plots hide them by default and their legends keep them one click away. The side-view entities
carry a static ``Transform3D`` scale (-1, -1, 1) that maps world (x, z) onto the 2D view seen from
+y (z up; a positive angle turns counter-clockwise).

All time series are on the duration timeline ``sim_time`` (s, stored as integer ns, rounded to
the nearest ns) and are sent in one ``send_columns`` call per entity. ``decimate`` only thins what
is *recorded*: the metrics shown in the summaries come from :class:`~flexbench.episode.Episode` and
were computed from the full-rate data. The default view is described in :mod:`.blueprint`.
"""

from .layout import SUMMARY_DECIMATE, TIMELINE, ViewOptions
from .names import entity_part, episode_path
from .viewer import open_viewer
from .write import write_recording

__all__ = ["write_recording", "open_viewer", "entity_part", "episode_path", "TIMELINE", "SUMMARY_DECIMATE",
           "ViewOptions"]
