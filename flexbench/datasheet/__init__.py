"""Frequency-domain datasheets of the closed loop, measured as on hardware (docs/datasheet.md).

One concept per module, in the order data flows:

* :mod:`~flexbench.datasheet.excitation` — the orthogonal random-phase multisine;
* :mod:`~flexbench.datasheet.injection` — the wrapper controller that injects it at the motor torque
  and at the measurement, around any controller;
* :mod:`~flexbench.datasheet.experiment` — the held-pose episode through the public harness;
* :mod:`~flexbench.datasheet.frf` — frequency responses from the periodic steady state;
* :mod:`~flexbench.datasheet.margins` — gain, phase and delay margins, Ms, bandwidth;
* :mod:`~flexbench.datasheet.modes` — closed-loop frequency and damping of each elastic mode;
* :mod:`~flexbench.datasheet.linear` — the model-based loop (nominal model + a declared linear form);
* :mod:`~flexbench.datasheet.amplitude` — the model check in the small-signal limit (half the amplitude,
  extrapolated to zero);
* :mod:`~flexbench.datasheet.sheet` — every controller x pose, written as md, csv, json and figures.
"""

from .experiment import Pose, Protocol, measure, parse_poses
from .sheet import PoseSheet, Source, datasheet, source_of, write_datasheet

__all__ = ["Pose", "Protocol", "measure", "parse_poses", "PoseSheet", "Source", "datasheet", "source_of",
           "write_datasheet"]
