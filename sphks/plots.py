"""Figures: the velocity profile with its fitted log law (the study's figure 7) and a
particle snapshot coloured by speed (figures 5 and 6). PNG, and PDF on request."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis.hydraulics import KARMAN, LOG_LAW_CONSTANT  # noqa: E402


def _save(fig, path: str, pdf: bool) -> list[str]:
    fig.savefig(path, dpi=120, bbox_inches="tight")
    written = [path]
    if pdf:
        fig.savefig(path.rsplit(".", 1)[0] + ".pdf", bbox_inches="tight")
        written.append(path.rsplit(".", 1)[0] + ".pdf")
    plt.close(fig)
    return written


def plot_profile(result: dict, path: str, pdf: bool = False, title: str = "") -> list[str]:
    """Measured u(z) with the fitted log law shifted to the pseudo-bottom z = d, and the parabola."""
    profile, fit, parabola = result["profile"], result["loglaw"], result["parabola"]
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.errorbar(profile.velocity, profile.z, xerr=profile.spread, fmt="o", ms=4, capsize=2,
                label="SPH, control-volume mean ± std")
    z = np.linspace(fit.displacement + 1.02 * fit.ks * np.exp(-LOG_LAW_CONSTANT * KARMAN),
                    result["depth"], 200)
    z = z[z > fit.displacement]
    u_log = (fit.friction_velocity / KARMAN * np.log((z - fit.displacement) / fit.ks)
             + LOG_LAW_CONSTANT * fit.friction_velocity)
    ax.plot(u_log, z, "r-", label=f"log law: ks = {fit.ks * 1e3:.2f} mm, d = "
            f"{fit.displacement * 1e3:.1f} mm, R² = {fit.r_squared:.3f}")
    a, b, c = parabola.coefficients
    zp = np.linspace(profile.z.min(), profile.z.max(), 100)
    ax.plot(a + b * zp + c * zp**2, zp, "k--", lw=1, label=f"parabola, R² = {parabola.r_squared:.3f}")
    ax.axhline(fit.displacement, color="grey", lw=0.8, ls=":", label="pseudo-bottom z = d")
    ax.set_xlabel("streamwise velocity u (m/s)")
    ax.set_ylabel("height above the bed z (m)")
    ax.set_title(title or f"n = {result['manning_n']:.4f}, V = {result['bulk_velocity']:.2f} m/s")
    ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path, pdf)


def plot_snapshot(position, velocity, boundary, path: str, pdf: bool = False,
                  title: str = "") -> list[str]:
    """Fluid particles coloured by speed (m/s) over the boundary particles (x-z view)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    speed = np.linalg.norm(velocity, axis=-1)
    ax.scatter(boundary[:, 0], boundary[:, -1], s=4, c="k", label="boundary particles")
    sc = ax.scatter(position[:, 0], position[:, -1], s=8, c=speed, cmap="viridis",
                    label="fluid particles")
    fig.colorbar(sc, ax=ax, label="speed |u| (m/s)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper right")
    return _save(fig, path, pdf)
