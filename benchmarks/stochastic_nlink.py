"""The stochastic scheme on the two-link arm: what the blow sizing and the coupled shaping filter change.

    python benchmarks/stochastic_nlink.py

For the `two-link` suite's nominal scenario, under the identification rules ``fixed`` (the paper's
0.05 N m s blow) and ``vibration-to-noise`` (ratio 100): each joint's blow and identified q, the
coupled fit's modes, and the dominant closed-loop eigenvalues at rest (flexbench.analysis) of the
composite controller and of the suite's stochastic variants; then the static gain of the identified
coupled filter against the rigid effect of a constant motor torque, and one 5 s episode (seed 0) with
the identified B and with ``B = Lambda_b (J_l + J_m)^-1``; first, the blow the rule sizes on the
single link. Used in docs/paper.md and docs/identification.md ("The scheme on n
links").
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from pathlib import Path

import numpy as np

from flexbench.analysis import closed_loop_eigenvalues, dominant_modes
from flexbench.estimation.shaping import CoupledShapingFilter
from flexbench.harness import run_episode, runtime_for
from flexbench.identify import IdentificationSpec, _rigid_cutoff, size_impulses
from flexbench.scenario import ControllerSpec, load_suite

VARIANTS = ("stochastic", "stochastic-coupled", "stochastic-coupled-modal")


def single_link_blow() -> None:
    """The blow the rule sizes on the `paper` suite's single link, and the ratio of the paper's 0.05 N m s."""
    s = next(x for x in load_suite(Path(__file__).with_name("paper.toml")).scenarios if x.name == "nominal")
    rt = runtime_for(s)
    th0 = rt.ref[0, 0]
    cutoff = _rigid_cutoff(rt.nominal, th0, rt.nominal.gravity(th0))
    sigma = s.measurement.std_by_channel["theta"]
    hammer, _ = size_impulses(IdentificationSpec(impulse_rule="vibration-to-noise"), rt.nominal, th0, sigma, cutoff,
                              s.control_period)
    print(f"single link (paper nominal): the rule's blow {hammer[0]:.4f} N m s; 0.05 N m s gives a ratio of "
          f"{100 * 0.05 / hammer[0]:.1f}")


def main() -> None:
    single_link_blow()
    suite = load_suite(Path(__file__).with_name("two-link.toml"))
    specs = {c.name: c for c in suite.controllers}
    nominal = next(s for s in suite.scenarios if s.name == "nominal")
    rules = {"fixed": IdentificationSpec(), "vibration-to-noise": IdentificationSpec(impulse_rule="vibration-to-noise")}
    for rule, ident in rules.items():
        s = dataclasses.replace(nominal, identification=ident)
        res = runtime_for(s).identification()
        sf = res.shaping
        print(f"rule {rule}: hammer {np.round(res.hammer_impulse, 4).tolist()} N m s, motor "
              f"{np.round(res.motor_impulse, 4).tolist()} N m s; per-joint q {[float(f'{q:.3g}') for q in sf.q]}")
        if sf.coupled is not None:
            w, z, shapes = sf.coupled.modes()
            print(f"  coupled: omega {np.round(w, 3).tolist()} rad/s, zeta {np.round(z, 4).tolist()}, shapes "
                  f"{np.round(shapes, 3).tolist()}")
        for name in ("composite",) + VARIANTS:
            if name == "composite" and rule != "fixed":
                continue
            lam = closed_loop_eigenvalues(s, specs[name], settle=1.0)
            print(f"  {name:26s} {', '.join(dominant_modes(lam, 2))}")
    s = dataclasses.replace(nominal, identification=rules["vibration-to-noise"])
    rt = runtime_for(s)
    sf, nom, th0 = rt.identification().shaping, rt.nominal, rt.ref[0, 0]
    c = sf.coupled
    G = np.linalg.inv(nom.link_inertia(th0) + np.diag(nom.J_m))    # a constant motor torque's rigid effect
    print(f"static gain Lambda_b^-1 B = {np.linalg.solve(c.Lambda_b, c.B).round(3).tolist()}, "
          f"(J_l + J_m)^-1 = {G.round(3).tolist()}")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "identify.json"
        fixed = CoupledShapingFilter(c.Lambda_b, c.Lambda_a, c.Lambda_b @ G, c.Q)
        path.write_text(json.dumps(dataclasses.replace(sf, coupled=fixed).to_dict()))
        for name in VARIANTS[1:]:
            p = specs[name].param_dict
            for label, extra in (("identified B", {}), ("B = Lambda_b (J_l + J_m)^-1", {"shaping": str(path)})):
                ep = run_episode(s, ControllerSpec("stochastic", {**p, **extra}), 0)
                print(f"  {name}, {label}: RMS error {ep.metrics['rms_error']:.4f} rad")
                if name == "stochastic-coupled" and not extra:
                    time_series(ep)


def time_series(ep) -> None:
    """The tracking error every 0.5 s and the EKF's largest error in theta over the episode."""
    est = np.abs(ep.theta - ep.telemetry["theta_hat"]).max()
    print(f"    largest |theta - theta_hat| {est:.2e} rad; e(t) (rad):")
    for t in np.arange(0.5, ep.t[-1] + 1e-9, 0.5):
        k = int(np.argmin(np.abs(ep.t - t)))
        print(f"    t = {t:3.1f} s: e = {np.round(ep.e[k], 3).tolist()}")


if __name__ == "__main__":
    main()
