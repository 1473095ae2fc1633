"""The datasheet's model-based loop against the measured one as the excitation's amplitude changes.

On the two-link suite's nominal scenario (the nominal arm is the real one), pd-gravity held at the
``mid`` pose, the default protocol with the torque excitation's rms scaled: a linear loop whose
model is right leaves ``model_error`` independent of the amplitude; what grows in proportion to it
is the arm's own nonlinearity (the distortion, the unexcited lines over the excited ones, grows
with it too). Also printed: the line where the difference is largest, the model's loop gain there
and the difference of the input sensitivities, ``|S - S_model|``; and where the datasheet measured
the pose again at half the amplitude (``model_error`` above the tolerance), the error extrapolated to
zero amplitude and the verdict. docs/datasheet.md, "The model beside the measurement".

    python benchmarks/datasheet_amplitude.py [SUITE] [POSE]
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from flexbench.datasheet.experiment import Protocol, parse_poses
from flexbench.datasheet.sheet import datasheet, source_of

RMS = (0.025, 0.05, 0.1, 0.2)


def main(suite: str = "two-link", pose: str = "mid") -> None:
    source = source_of(suite, ["pd-gravity"])
    source = dataclasses.replace(source, scenarios=source.scenarios[:1])
    print(f"{suite}, scenario {source.scenarios[0].name}, pd-gravity at {pose}; default protocol but the torque rms")
    print(f"{'torque rms (N m)':>17} {'status':>7} {'model_error':>12} {'per joint':>22} {'distortion':>11} "
          f"{'worst: joint, f (Hz), |L_model|, |S - S_model|':>48} {'model_error_zero':>17} {'agrees':>7}")
    for rms in RMS:
        (s,) = datasheet(source, parse_poses(pose), dataclasses.replace(Protocol(), torque_rms=rms))
        j = max(range(len(s.joints)), key=lambda i: s.joints[i].model_error)
        js = s.joints[j]
        L, Lm = np.asarray(js.L), np.asarray(js.L_model)
        k = int(np.argmax(np.abs(L - Lm) / (1 + np.abs(Lm))))
        dS = abs(js.S[k] - js.S_model[k])
        print(f"{rms:>17g} {s.status:>7} {s.model_error:>12.3g} {', '.join(f'{x.model_error:.3g}' for x in s.joints):>22} "
              f"{s.distortion:>11.3g} {f'{j + 1}, {js.f[k]:g}, {abs(Lm[k]):.3g}, {dS:.2g}':>48} "
              f"{s.model_error_zero:>17.3g} {str(s.check.agrees).lower():>7}")


if __name__ == "__main__":
    main(*sys.argv[1:])
