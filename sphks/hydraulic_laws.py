"""The study's open-channel laws, below every module that needs them: von Karman's
constant, the rough-wall log law's constant, g, the ks-n relations (the depth-averaged log
law equated with Manning's, study eq. 7, and Manning-Strickler, eq. 8) and the two depths a
flow's hydraulic quantities can use (``DEPTHS``) and the one they use by default (``DEPTH``).

Plain numpy, no sphks imports: the config (``calibration.target_ks`` to n), the calibration
settings (each condition's target, ``Settings.depth``) and the analysis (``sphks.analysis``)
all read them here, so that neither the config nor the settings imports the analysis
package, which reads run files with the config (``analysis.run_file``).

SI units: depths and ks in m, g in m/s^2; n in s/m^(1/3).
"""

from __future__ import annotations

import numpy as np

KARMAN = 0.41
GRAVITY = 9.81
LOG_LAW_CONSTANT = 8.5  # rough-wall log law: u/u* = ln(z/ks)/kappa + 8.5 (study eq. 6)

# the depths a flow's hydraulic quantities can use (``analysis.channel_run.analyze_channel``
# and the calibrator's, ``Settings.depth``): "volume", the depth the fluid's mass fills at
# rest density, or "surface", the free surface's level as the study measured it
DEPTHS = ("volume", "surface")
# the one default of every n sphks reports (the calibration's, ``sphks analyze``'s, a
# sweep's): the volume depth, V times which is the unit discharge exactly; the free surface
# of a weakly compressible fluid stands 5-37 % above it as its surface particles spread
# apart (docs/calibration.md), so n with the surface depth drifts with that artefact
DEPTH = "volume"


def n_from_ks_loglaw(ks, depth, kappa=KARMAN, g=GRAVITY):
    """n from ks by equating Manning with the depth-averaged rough log law (study eq. 7).

    V/u* = R^(1/6)/(n sqrt g) = ln(H/ks)/kappa + 8.5 - 1/kappa (wide channel, R = H).
    """
    ratio = np.log(np.asarray(depth) / np.asarray(ks)) / kappa + LOG_LAW_CONSTANT - 1.0 / kappa
    return np.asarray(depth) ** (1 / 6) / (np.sqrt(g) * ratio)


def ks_from_n_loglaw(n, depth, kappa=KARMAN, g=GRAVITY):
    """ks = H / exp[kappa H^(1/6)/(n sqrt g) + 1 - 8.5 kappa], the inverse of ``n_from_ks_loglaw``."""
    depth = np.asarray(depth)
    return depth / np.exp(kappa * depth ** (1 / 6) / (np.asarray(n) * np.sqrt(g))
                          + 1.0 - LOG_LAW_CONSTANT * kappa)


def n_from_ks_strickler(ks, g=GRAVITY):
    """Manning-Strickler (study eq. 8): n = ks^(1/6) / (8.1 sqrt g)."""
    return np.asarray(ks) ** (1 / 6) / (8.1 * np.sqrt(g))


def ks_from_n_strickler(n, g=GRAVITY):
    """The inverse of ``n_from_ks_strickler``: ks = (8.1 sqrt(g) n)^6."""
    return (8.1 * np.sqrt(g) * np.asarray(n)) ** 6
