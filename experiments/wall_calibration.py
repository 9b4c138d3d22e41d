"""Calibrate the log-law wall roughness k_s to a target n in the study's 2D cell.

    python experiments/wall_calibration.py NAME [NAME ...]     # e.g. n012_S001

NAME = n<target x 1000>_S<slope digits>: n010_S001, n012_S001, n014_S001, n012_S0005,
n012_S002. Each runs ``sphks calibrate`` on configs/study/R1_S<slope>.toml with
calibration.control = "wall_roughness" (the rows parked below the bed: a smooth bed),
model.wall = "lennard_jones+log_law", the mixing-length closure on the layer-mean shear
(l_m = kappa z, docs/wall_shear.md: the closure with which this wall holds uniform flow),
``REPLICAS`` replicas, Lennard-Jones D = 40 m^2/s^2 (D does not move n with the normal
repulsion, docs/wall_shear.md),
starting from k_s where the log law itself gives the target (3 % low: the measured n was
2-6 % below the law's, docs/wall_shear.md), the fluid at the law's depth-averaged velocity
and c0 = max(10 V0, 10 sqrt(g H)), spin-ups of 6 s for the first iterate and 15 s for
the confirmation, both from a plug at V0 (the iterates steer by n_f, which settles first;
the confirmation judges the bed-slope n, which needs V uniform: after 6 s it still read
n = 0.01225 with n_f = 0.01194 at the k_s whose first iterate read n_f = 0.01194).
Reports (STEM.md, .json, _convergence.png) and the
command's output go to experiments/results/wall_calibration/.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

from scipy.optimize import brentq

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from wall_shear import DEPTH, G, predicted_velocity  # noqa: E402

RESULTS = os.path.join(HERE, "results", "wall_calibration")
REPLICAS = 1
"""One trajectory per measurement: with 2 replicas (one vmapped batch) a member's particles
crossed the bed after 1-4.5 s at D = 10 and 40 (n = 0.010 and 0.012, 2026-12-21), where the
same cell run alone (``sphks.driver.simulate``, 6 s) and the calibrator with 1 replica did
not; the confirmation is then one fresh start (experiments/wall_targets.py gives two)."""
SLOPES = {"S0005": 0.005, "S001": 0.01, "S002": 0.02}


def law_n(ks: float, slope: float) -> float:
    """The log law's n of uniform flow over k_s (wide channel, R = H)."""
    return DEPTH ** (2 / 3) * slope ** 0.5 / predicted_velocity(ks, slope)


def command(name: str) -> list[str]:
    target_part, slope_part = name.split("_")
    target, slope = int(target_part[1:]) / 1000.0, SLOPES[slope_part]
    ks = brentq(lambda k: 0.97 * law_n(k, slope) - target, 1e-7, 0.19)
    v0 = predicted_velocity(ks, slope)
    c0 = max(10.0 * v0, 10.0 * math.sqrt(G * DEPTH))
    config = os.path.join(HERE, "..", "configs", "study", f"R1_{slope_part}.toml")
    sets = ["model.wall=\"lennard_jones+log_law\"", "model.turbulence=\"mixing_length\"",
            "model.mixing_length_strain=\"layer\"", "calibration.control=\"wall_roughness\"",
            f"physics.wall_roughness={ks:.6g}", f"calibration.replicas={REPLICAS}",
            f"geometry.initial_velocity={v0:.4f}", f"geometry.expected_velocity={v0:.4f}",
            f"physics.sound_speed={c0:.4f}", "run.steps_per_chunk=500",
            "physics.wall_strength=40.0", "calibration.initial_spin_up=6.0",
            "calibration.confirm_spin_up=15.0"]
    argv = [sys.executable, "-c", "import sys; from sphks.cli import main; "
            "sys.exit(main(sys.argv[1:]))", "calibrate", config, "--target-n", str(target),
            "-o", os.path.join(RESULTS, f"{name}.h5"), "--overwrite"]
    for s in sets:
        argv += ["--set", s]
    return argv


def main(names) -> int:
    os.makedirs(RESULTS, exist_ok=True)
    for name in names:
        with open(os.path.join(RESULTS, f"{name}.log"), "w") as log:
            log.write(" ".join(command(name)) + "\n")
            log.flush()
            code = subprocess.run(command(name), stdout=log, stderr=subprocess.STDOUT).returncode
            log.write(f"exit {code}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
