"""Figures: the velocity profile with its fitted log law (the study's figure 7) and a
particle snapshot coloured by speed (figures 5 and 6). PNG, and PDF on request."""

from __future__ import annotations

import math
import os
from collections import Counter

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .hydraulic_laws import (KARMAN, LOG_LAW_CONSTANT, ks_from_n_loglaw,  # noqa: E402
                             ks_from_n_strickler)
from .io.atomic import replacing  # noqa: E402


def save_figure(fig, path: str, pdf: bool) -> list[str]:
    """``path`` (PNG) and, with ``pdf``, the PDF beside it, each written atomically."""
    written = [path] + ([os.path.splitext(path)[0] + ".pdf"] if pdf else [])
    for target, fmt in zip(written, ("png", "pdf")):
        with replacing(target) as partial:
            fig.savefig(partial, format=fmt, dpi=120, bbox_inches="tight")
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
    # the log law is the result only under a log-law verdict (the table's ks_fit); else the
    # fit is drawn faint, labelled as rejected, without its ks and d
    accepted = result.get("ks_fit") is not None
    if accepted:
        ax.plot(u_log, z, "r-", label=f"log law: ks = {fit.ks * 1e3:.2f} mm, d = "
                f"{fit.displacement * 1e3:.1f} mm, R² = {fit.r_squared:.3f}")
    else:
        ax.plot(u_log, z, ":", color="tab:red", alpha=0.5, lw=1,
                label=f"log-law fit, rejected (verdict: {result.get('profile_shape', 'neither')}"
                      f"), R² = {fit.r_squared:.3f}")
    a, b, c = parabola.coefficients
    zp = np.linspace(profile.z.min(), profile.z.max(), 100)
    ax.plot(a + b * zp + c * zp**2, zp, "k--", lw=1, label=f"parabola, R² = {parabola.r_squared:.3f}")
    if accepted:
        ax.axhline(fit.displacement, color="grey", lw=0.8, ls=":", label="pseudo-bottom z = d")
    ax.set_xlabel("streamwise velocity u (m/s)")
    ax.set_ylabel("height above the bed z (m)")
    ax.set_title(title or f"n = {result['manning_n']:.4f}, V = {result['bulk_velocity']:.2f} m/s, "
                 f"{result.get('profile_shape', '')} profile".rstrip(", "))
    ax.legend(fontsize=8, loc="upper left")
    return save_figure(fig, path, pdf)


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
    ax.legend(fontsize=8, loc="upper right")
    return save_figure(fig, path, pdf)


def _groups(rows):
    """Rows grouped by their ``layout`` label, in first-seen order."""
    groups: dict[str, list] = {}
    for r in rows:
        groups.setdefault(r["layout"], []).append(r)
    return groups


def _depth_note(rows) -> str:
    """' (volume depth)' when the rows' n use the depth the mass fills, else ''."""
    return " (volume depth)" if rows and rows[0].get("reference_depth") == "volume" else ""


def _has_ks(r) -> bool:
    return r["ks_fit"] is not None and bool(np.isfinite(r["ks_fit"]))


def _ks(r) -> float:
    """A row's fitted ks, m (NaN where absent: None or NaN)."""
    return math.nan if r["ks_fit"] is None else float(r["ks_fit"])


def _profile_counts(rows) -> Counter:
    """The members' profile verdicts, counted: a row's ``profile_shape`` is one member's
    verdict ("neither") or, for a row that stands for several members (an atlas point),
    their counts ("2 neither, 1 parabolic")."""
    counts: Counter = Counter()
    for r in rows:
        for part in str(r.get("profile_shape", "neither")).split(", "):
            count, _, shape = part.partition(" ")
            if count.isdigit() and shape:
                counts[shape] += int(count)
            else:
                counts[part] += 1
    return counts


def _no_ks_text(rows) -> str:
    """Why a panel of fitted ks is empty: the members' profile verdicts, counted."""
    shapes = ", ".join(f"{c} {s}" for s, c in sorted(_profile_counts(rows).items()))
    return ("no member has a log-law profile, so no ks was fitted\n(ks is the log law's, "
            f"fitted only under a log-law verdict;\nthe members' profiles: {shapes})")


def _colours(count: int) -> list:
    """One colour per layout: tab10's up to 10, tab20's up to 20, else a continuous map (an
    atlas has dozens of layouts; zipping with tab10 dropped all but the first 10)."""
    if count <= 10:
        return list(plt.cm.tab10.colors)
    if count <= 20:
        return list(plt.cm.tab20.colors)
    return [plt.cm.viridis(k / max(count - 1, 1)) for k in range(count)]


def _say(ax, text: str) -> None:
    """``text`` in the middle of ``ax``: why the panel has nothing (else) to draw."""
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=9,
            wrap=True, bbox=dict(boxstyle="round", fc="white", ec="0.6"))


def plot_ks_against_n(rows, path: str, pdf: bool = False,
                      hollow: str = "not steady") -> list[str]:
    """The study's figure 9: fitted ks against n for every run, with eq. 7 (the log law at the
    runs' mean hydraulic radius) and eq. 8 (Manning-Strickler). ``rows``: dicts with
    layout, slope, manning_n, ks_fit, hydraulic_radius (and reference_depth, if the table
    used the volume depth); a row whose ``steady`` is false is drawn hollow, and the title
    says what that means (``hollow``)."""
    fig, ax = plt.subplots(figsize=(8, 5))
    radius = float(np.mean([r["hydraulic_radius"] for r in rows]))
    n_line = np.linspace(0.005, max(0.06, 1.1 * max(r["manning_n"] for r in rows)), 200)
    ax.plot(n_line, ks_from_n_loglaw(n_line, radius), "k-",
            label=f"log law, eq. 7 (R = {radius:.3f} m)")
    ax.plot(n_line, ks_from_n_strickler(n_line), "k--", label="Manning–Strickler, eq. 8")
    markers = "os^vD<>p"
    slopes = sorted({r["slope"] for r in rows})
    groups = _groups(rows)
    for (layout, group), colour in zip(groups.items(), _colours(len(groups))):
        for r in group:
            if _has_ks(r):
                ax.plot(r["manning_n"], r["ks_fit"], markers[slopes.index(r["slope"]) % 8],
                        color=colour, ms=7, label=f"{layout}, S = {r['slope']:g}",
                        mfc=colour if r.get("steady", True) else "none")
    ax.set_yscale("log")
    ax.set_xlabel(f"Manning n{_depth_note(rows)} (s/m$^{{1/3}}$)")
    ax.set_ylabel("equivalent sand roughness ks, log-law fit (m)")
    ax.set_title(f"ks against n (the study's figure 9; hollow: {hollow})")
    if not any(_has_ks(r) for r in rows):
        _say(ax, _no_ks_text(rows) + "\nshown: the reference curves only")
    # readable at the saved size: beside the axes, not over the points
    ax.legend(fontsize=9, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return save_figure(fig, path, pdf)


def plot_against_discharge(rows, path: str, pdf: bool = False,
                           hollow: str = "not steady") -> list[str]:
    """The study's figure 10: ks and n against the unit discharge q, one line per layout;
    a row whose ``steady`` is false is drawn hollow (the titles: ``hollow``)."""
    groups = _groups(rows)
    many = len(groups) > 10   # one legend below both panels instead of one in each
    legend_rows = math.ceil(len(groups) / 4) if many else 0
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4 + 0.18 * legend_rows))
    for (layout, group), colour in zip(groups.items(), _colours(len(groups))):
        group = sorted(group, key=lambda r: r["unit_discharge"])
        q = [r["unit_discharge"] for r in group]
        ax1.plot(q, [_ks(r) for r in group], "-", color=colour, label=layout)
        ax2.plot(q, [r["manning_n"] for r in group], "-", color=colour, label=layout)
        for r in group:
            face = colour if r.get("steady", True) else "none"
            ax1.plot(r["unit_discharge"], _ks(r), "o", color=colour, mfc=face)
            ax2.plot(r["unit_discharge"], r["manning_n"], "o", color=colour, mfc=face)
    with_ks = any(_has_ks(r) for r in rows)
    if with_ks:
        ax1.set_yscale("log")
    else:   # nothing to draw: say why, with no made-up axis range
        ax1.cla()
        ax1.set_xticks([])
        ax1.set_yticks([])
        _say(ax1, _no_ks_text(rows))
    for ax, label, what in ((ax1, "ks, log-law fit (m)", "ks"),
                            (ax2, f"Manning n{_depth_note(rows)} (s/m$^{{1/3}}$)", "n")):
        ax.set_xlabel("unit discharge q (m$^2$/s)")
        ax.set_ylabel(label)
        ax.set_title(f"{what} against q (figure 10; hollow: {hollow})")
        if not many and (ax is ax2 or with_ks):
            ax.legend(fontsize=9)
    fig.tight_layout()
    if many:
        height = 4 + 0.18 * legend_rows
        fig.subplots_adjust(bottom=(0.9 + 0.18 * legend_rows) / height)
        fig.legend(*ax2.get_legend_handles_labels(), loc="lower center", ncol=4, fontsize=7,
                   frameon=False)
    return save_figure(fig, path, pdf)
