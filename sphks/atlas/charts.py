"""The atlas's charts (matplotlib, PNG and optionally PDF).

- the map: one panel per slope (and depth) in (e / r0, s / e), each point coloured by its
  flow state, with contours of n over the one-flow points and n written beside each point;
- n against the unit discharge q per layout (the study's figure 10, ``plots``);
- ks against n with eqs. 7 and 8 (the study's figure 9, ``plots``).
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.tri as mtri  # noqa: E402
from matplotlib.ticker import ScalarFormatter  # noqa: E402
import numpy as np  # noqa: E402

from ..plots import plot_against_discharge, plot_ks_against_n, save_figure  # noqa: E402
from .verdict import NONE, ONE, TWO  # noqa: E402

COLOURS = {ONE: "tab:green", TWO: "tab:red", NONE: "tab:gray"}


def _panels(points: list[dict]) -> list[tuple[tuple[float, float], list[dict]]]:
    groups: dict[tuple[float, float], list[dict]] = {}
    for p in points:
        groups.setdefault((p["depth_nominal"], p["slope"]), []).append(p)
    return sorted(groups.items())


def plot_map(points: list[dict], path: str, pdf: bool = False) -> list[str]:
    """The flow-state map in (e / r0, s / e), one panel per (depth, slope)."""
    panels = _panels(points)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels) + 1.0, 4.4),
                             squeeze=False)
    for ax, ((depth, slope), group) in zip(axes[0], panels):
        x = np.array([p["elevation_over_range"] for p in group])
        y = np.array([p["spacing_over_elevation"] for p in group])
        n = np.array([p["manning_n"] for p in group])
        one = np.array([p["flow_state"] == ONE for p in group])
        contoured = False
        if one.sum() >= 3 and len(set(x[one])) > 1 and len(set(y[one])) > 1:
            try:
                tri = mtri.Triangulation(x[one], np.log(y[one]))
                lines = ax.tricontour(tri.x, np.exp(tri.y), tri.triangles, n[one], levels=6,
                                      colors="0.35", linewidths=0.8)
                ax.clabel(lines, fmt="%.3f", fontsize=8)
                contoured = True
            except (ValueError, RuntimeError):   # collinear points: no contour to draw
                pass
        if not contoured:
            k = int(one.sum())
            ax.text(0.02, 0.02, f"no n contours: {k} one-flow point{'' if k == 1 else 's'} "
                    "here; contours need 3 not all in a line", transform=ax.transAxes,
                    fontsize=8, color="0.3")
        for state, colour in COLOURS.items():
            pick = np.array([p["flow_state"] == state for p in group])
            if pick.any():
                ax.scatter(x[pick], y[pick], s=60, color=colour, label=state, zorder=3,
                           edgecolor="k", linewidth=0.5)
        for xi, yi, p in zip(x, y, group):
            # one flow: its n; otherwise each start's (their mean is no flow's n)
            values = [p["manning_n"]] if p["flow_state"] == ONE else list(
                np.atleast_1d(p["start_n"]))
            text = "/".join(f"{v:.3f}" for v in values if math.isfinite(v))
            if text:
                ax.annotate(text, (xi, yi), textcoords="offset points", xytext=(5, 4),
                            fontsize=7 if len(values) > 1 else 8)
        ax.set_yscale("log")
        # the grid's edge points whole, with room for their labels (contours stick the
        # limits to the data: set them)
        pad = 0.12 * (x.max() - x.min()) if x.max() > x.min() else 0.1 * x.max()
        ax.set_xlim(x.min() - pad, x.max() + 1.6 * pad)
        ax.set_ylim(y.min() / 1.2, y.max() * 1.25)
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(ScalarFormatter())
        ax.tick_params(axis="y", which="minor", labelsize=7)
        ax.set_xlabel("row elevation e / r0")
        ax.set_ylabel("row spacing s / e")
        ax.set_title(f"S = {slope:g}, H = {depth:g} m")
        ax.legend(fontsize=9, loc="upper right")
    fig.suptitle("flow state and Manning n (contours over the one-flow points; a/b: each "
                 "start's n where they disagree)", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, pdf)


HOLLOW = "not one flow"   # what a hollow marker of the study's figures means in the atlas's


def _figure_rows(points: list[dict]) -> list[dict]:
    """The points as the study's figures' rows (``plots``): one layout label per (e, s);
    a point that is not one flow is drawn hollow (``HOLLOW``), its members' profile
    verdicts counted ("2 neither, 1 parabolic")."""
    return [dict(layout=f"e = {1e3 * p['elevation']:.3g} mm, s = {1e3 * p['spacing']:.3g} mm",
                 slope=p["slope"], manning_n=p["manning_n"], ks_fit=p["ks_fit"],
                 hydraulic_radius=p["hydraulic_radius"], unit_discharge=p["unit_discharge"],
                 steady=p["flow_state"] == ONE, profile_shape=p["profile_shapes"],
                 reference_depth="volume") for p in points]


def plot_discharge(points: list[dict], path: str, pdf: bool = False) -> list[str]:
    """ks and n against q per layout (the study's figure 10; hollow: not one flow)."""
    return plot_against_discharge(_figure_rows(points), path, pdf, hollow=HOLLOW)


def plot_ks(points: list[dict], path: str, pdf: bool = False) -> list[str]:
    """Fitted ks against n with eqs. 7 and 8 (the study's figure 9; hollow: not one flow)."""
    return plot_ks_against_n(_figure_rows(points), path, pdf, hollow=HOLLOW)


CHARTS = {"_map": plot_map, "_discharge": plot_discharge, "_ks": plot_ks}
