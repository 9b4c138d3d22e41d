"""The calibration's lines: an iterate's progress line (one condition: ``_iterate_line``;
several: ``iterate_line``), a gradient's 95 % band, a central difference, a point of the
loop, the conditions' labels and misses (for log lines and status texts)."""

from __future__ import annotations

import math

from ..calibration_settings import ROUGHNESS_SCALE, WALL_CONTROL, Settings, roughness_of
from .records import Iterate, Verdict


def _iterate_line(it: Iterate, target: float, wall: bool = False) -> str:
    """The progress line of one iterate: where it stands (k_s alone when ``wall``, the wall
    roughness being the control and the rows parked; else e and s, and k_s if not 0), its n,
    V and gradient."""
    nan = math.nan
    moved = (("k_s", it.dn_dks, nan),) if wall else (
        ("e", it.dn_de, it.dn_de_half_width), ("s", it.dn_ds, it.dn_ds_half_width),
        ("k_s", it.dn_dks, nan))
    parts = [f"dn/d{p} = {v:.3g}{gradient_band(half)}/m" for p, v, half in moved
             if not math.isnan(v)]
    source = it.gradient_source + (", ± 95 % over the replicas" if any(
        math.isfinite(half) for _, _, half in moved) else "")
    grad = f"  {'  '.join(parts)} ({source})" if parts else ""
    count = len(it.replica_n)
    ensemble = (f"± {it.n_half_width:.1%} (95 %, {count} replicas: "
                f"{' '.join(f'{v:.4f}' for v in it.replica_n)}; {_regimes(it)})"
                if count > 1 else f"± {it.n_error:.1%}")
    if wall:
        at = f"k_s = {it.wall_roughness * 1e3:7.4g} mm"
    else:
        at = (f"e = {it.elevation * 1e3:7.3f} mm  s = {it.spacing * 1e3:7.3f} mm" +
              (f"  k_s = {it.wall_roughness * 1e3:.4g} mm" if it.wall_roughness
               or not math.isnan(it.dn_dks) else ""))
    return (f"iter {it.iteration:2d}  {at}  n = {it.manning_n:.5f} {ensemble} (target "
            f"{target:.5f}, {it.relative_error:+.2%})  "
            f"V = {it.bulk_velocity:.3f} m/s{_flow_word(it)}{grad}  "
            f"[{it.wall_seconds:.0f} s]")


def gradient_band(half_width: float) -> str:
    """" ± 0.8" of a gradient's finite 95 % half-width (1/m), else nothing."""
    return f" ± {half_width:.2g}" if math.isfinite(half_width) else ""


def _regimes(it: Iterate) -> str:
    """The replicas' regimes in an iterate line: "all confined", or the verdict."""
    found = sorted(set(it.replica_regimes.split(","))) if it.replica_regimes else []
    if it.regime_verdict == "single":
        return f"all {found[0]}" if found else "one regime"
    return it.regime_verdict or "no regime"


def _flow_word(it: Iterate) -> str:
    return " (runaway)" if it.runaway else "" if it.steady else " (drifting)"


def iterate_line(it: Iterate, wall: bool = False) -> str:
    """The log line of an iterate of several conditions: the layout (k_s alone when
    ``wall``: the wall roughness moves, the rows parked), then each condition's n +- its
    95 % interval and its miss."""
    parts = []
    for c in it.conditions:
        band = f" ± {c.half_width:.1%}" if math.isfinite(c.half_width) else ""
        two = f", {c.verdict}" if Verdict.of(c.verdict).ambiguous else ""
        parts.append(f"{condition_label(c.slope, c.depth)}: n = {c.manning_n:.5f}{band} "
                     f"({c.error:+.2%}{two})")
    at = (f"k_s = {it.wall_roughness * 1e3:7.4g} mm" if wall else
          f"e = {it.elevation * 1e3:7.3f} mm  s = {it.spacing * 1e3:7.3f} mm")
    return (f"iter {it.iteration:2d}  {at}  {';  '.join(parts)}{_flow_word(it)}  "
            f"({it.gradient_source})  [{it.wall_seconds:.0f} s]")


def _difference_text(name: str, sides: tuple, n: tuple, slope: float) -> str:
    """A central difference for the log: the two sides' n and the slope, the rows' e or s
    in m (dn/de per m), the wall control as k_s in mm with dn/dw (w = ln(1 + k_s / K), no
    unit)."""
    if name == WALL_CONTROL:
        return (f"n(k_s = {roughness_of(sides[0]) * 1e3:.4g} mm) = {n[0]:.5g}, n(k_s = "
                f"{roughness_of(sides[1]) * 1e3:.4g} mm) = {n[1]:.5g} -> dn/dw = {slope:.4g} "
                f"(w = ln(1 + k_s / {ROUGHNESS_SCALE:g} m))")
    return (f"n({sides[0]:.4g}) = {n[0]:.5g}, n({sides[1]:.4g}) = {n[1]:.5g} -> "
            f"dn/d{name[0]} = {slope:.4g} per m")


def _point(values: dict, names) -> str:
    """A point of the loop in words: the wall's k_s (mm) when the wall control moves alone
    (``names``), else the rows' e and s (mm)."""
    if tuple(names) == (WALL_CONTROL,):
        return f"k_s = {roughness_of(values[WALL_CONTROL]) * 1e3:.4g} mm"
    return f"e = {values['elevation'] * 1e3:.3g} mm, s = {values['spacing'] * 1e3:.4g} mm"


def condition_label(slope: float, depth: float | None = None) -> str:
    """A condition in a line: "S = 0.01", or with a depth list "H = 0.08 m, S = 0.01"."""
    return f"S = {slope:g}" if depth is None else f"H = {depth:g} m, S = {slope:g}"


def condition_labels(slopes, depths=None) -> list[str]:
    """``condition_label`` of each condition (``depths`` None or empty: slopes alone)."""
    return [condition_label(s, h) for s, h in zip(slopes, depths or [None] * len(slopes))]


def _label_of(c, settings: Settings) -> str:
    """``condition_label`` of a condition's confirmation (``ConditionConfirmation``; its depth
    named with a depth list)."""
    return condition_label(c.slope, c.condition_depth if settings.depths else None)


def misses(labels, n, targets) -> str:
    """Each condition's n and its relative miss, for status lines (``labels``:
    ``condition_labels``)."""
    return "; ".join(f"{label}: n = {v:.5g} ({(v - t) / t:+.2%} from {t:.5g})"
                     for label, v, t in zip(labels, n, targets))


def _named(labels, flags) -> str:
    """The flagged conditions in a line: "S = 0.005, 0.01" (slopes alone) or their labels."""
    chosen = [label for label, flag in zip(labels, flags) if flag]
    if all(label.startswith("S = ") for label in chosen):
        return "S = " + ", ".join(label.removeprefix("S = ") for label in chosen)
    return "; ".join(chosen)
