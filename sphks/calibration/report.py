"""A calibration's report: HDF5 (``io.calibration_report``), JSON, markdown and the
convergence plot, each written atomically (``io.atomic``).

``STEM.h5`` holds the numbers, the history and, while the calibration runs, what
``--resume`` continues from (it is rewritten after every finished iterate);
``STEM.json`` (the same numbers, and under "transfer" the transfer block,
``io.transfer``: what another SPH code must reproduce to use the result), ``STEM.md`` (a
table a person reads, with the block as its section "Use the result elsewhere"),
``STEM_convergence.png`` (n against iteration with the target band, and what moved: e
and s, or the wall roughness k_s when it is the control) and, when rows moved,
``STEM_layout.csv`` (one periodic cell's row particles) are written at the end.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np

from ..calibration_settings import WALL_CONTROL
from ..geometry.roughness import RoughnessLayout
from ..io.atomic import replacing, write_text
from ..io.calibration_report import IN_PROGRESS, write_report_file
from ..io.paths import derived
from ..io.provenance import origin
from ..io.transfer import transfer_block, transfer_text, write_layout_csv
from .confirm import confirmation_problems
from .lines import condition_label, gradient_band
from .records import Confirmation, Iterate, Result


LAYOUT_SUFFIX = "_layout.csv"


def report_paths(output: str, pdf: bool = False, layout: bool = True) -> list[str]:
    """The files a calibration writes for ``output``: STEM.h5, .json, .md, _convergence.png
    (and _convergence.pdf with ``pdf``), and with ``layout`` (the rows moved, not the
    log-law wall's k_s) _layout.csv."""
    suffixes = ([".h5", ".json", ".md", "_convergence.png"] + (["_convergence.pdf"] if pdf else [])
                + ([LAYOUT_SUFFIX] if layout else []))
    return [derived(output, suffix) for suffix in suffixes]


def _clean(value):
    """JSON-safe: NaN -> None, numpy scalars -> Python."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    return value


def moved_wall(result: Result) -> bool:
    """Whether the calibration moved the log-law wall's k_s (the rows parked), not the rows."""
    return result.control == WALL_CONTROL


def control_text(result: Result) -> str:
    """What the calibration found, in a line: k_s with the wall control, else e and s."""
    if moved_wall(result):
        return (f"wall roughness k_s = {result.wall_roughness * 1e3:.4g} mm on the smooth bed "
                "(rows parked)")
    return (f"layout: e = {result.layout.elevation * 1e3:.3f} mm, s = "
            f"{result.layout.spacing * 1e3:.3f} mm")


def control_series(result: Result) -> tuple[str, list[tuple[str, str, list[float]]]]:
    """The convergence plot's lower panel: its y label and (label, marker, values in mm)
    per iterate of what moved (k_s with the wall control, else e and s)."""
    if moved_wall(result):
        return "wall roughness (mm)", [("wall roughness k_s", "o-",
                                        [h.wall_roughness * 1e3 for h in result.history])]
    return "layout (mm)", [("row elevation e", "o-", [h.elevation * 1e3 for h in result.history]),
                           ("row spacing s", "s-", [h.spacing * 1e3 for h in result.history])]


def result_transfer(result: Result, case) -> dict:
    """The transfer block (``io.transfer``) of ``result`` in its cell ``case`` (the first
    depth's): the rows found (none with the wall control: they are parked), the wall's
    k_s (the one found with the wall control), every condition with its target n."""
    info, wall = case.info, moved_wall(result)
    conditions = [dict(depth=c.depth, slope=c.slope, target_n=c.target_n)
                  for c in result.settings.conditions(info.depth, info.slope)]
    return transfer_block(case, RoughnessLayout(0.0, 0.0) if wall else result.layout,
                          wall_roughness=result.wall_roughness if wall else None,
                          conditions=conditions)


def transfer_markdown(block: dict, layout_file: str | None, wall: bool) -> list[str]:
    """The report's section "Use the result elsewhere": the block as text, and the layout
    file (``layout_file``, its name) or why there is none (``wall``: the log-law wall's
    k_s is the result, else the rows came down to e = 0)."""
    particles = (f"The rows' particles of one periodic cell, ready for another code's "
                 f"boundary file: `{layout_file}` (x, z or x, y, z in m with the bed at "
                 "z = 0, and each particle's row; the rows only, not the flat bed)."
                 if layout_file else
                 "No layout file: the log-law wall's k_s is the result (the rows parked "
                 "below the bed), so there are no rows to carry over; another code needs "
                 "the wall law and k_s above." if wall else
                 "No layout file: the rows were calibrated down to e = 0, the bed plane, "
                 "so no row stands above it.")
    return ["", "## Use the result elsewhere", "",
            "What another SPH code must reproduce for this result to give the target n "
            "(STEM.json's \"transfer\"; docs/transfer.md):", "",
            "```", *transfer_text(block).rstrip("\n").splitlines(), "```", "", particles]


# the depth in R and n of every n a report gives (``Settings.depth``), as ``sphks analyze``
# names it: its default is the calibration's, so a calibrated layout's run reproduces n
DEPTH_TEXT = {"volume": "the volume depth M / (rho0 L B) (sphks analyze's default, "
                        "manning_n_volume)",
              "surface": "the free surface's level (sphks analyze --depth surface, "
                         "manning_n_surface)"}


def markdown(result: Result, transfer: dict | None = None,
             layout_file: str | None = None) -> str:
    """The report as markdown (what moved: k_s with the wall control, else e and s); with
    the ``transfer`` block its section "Use the result elsewhere" (``transfer_markdown``)."""
    s = result.settings
    wall = moved_wall(result)
    found = ([f"| wall roughness k_s (log-law wall, rows parked) | "
              f"{result.wall_roughness * 1e3:.4g} mm |"] if wall else
             [f"| row elevation e | {result.layout.elevation * 1e3:.3f} mm |",
              f"| row spacing s | {result.layout.spacing * 1e3:.3f} mm |"])
    lines = [
        "# Roughness calibration", "",
        f"Status: **{result.status}**", "",
        "| quantity | value |", "|---|---|",
        f"| target n | {s.target_n:.5f} |",
        f"| achieved n (last iterate) | {result.achieved_n:.5f} |",
        f"| depth of every n (in R) | {s.depth}: {DEPTH_TEXT[s.depth]} |",
        *found,
        f"| iterations | {len(result.history)} |",
        f"| wall time | {result.wall_seconds:.0f} s |",
    ]
    if result.confirmation:
        lines += _confirmation_rows(result.confirmation)
    if result.reachable is not None:
        lines.append(f"| reachable n within the bounds | {result.reachable[0]:.5f} .. "
                     f"{result.reachable[1]:.5f} |")
    if result.conditions:
        targets = sorted({c.target_n for c in result.conditions})
        lines[lines.index(f"| target n | {s.target_n:.5f} |")] = (
            f"| target n (every condition) | {s.target_n:.5f}"
            f"{f' (ks = {s.target_ks:g} m, eq. 7)' if s.target_ks is not None else ''} |"
            if len(targets) == 1 else
            f"| target n (each condition's: eq. 7 at its depth, ks = {s.target_ks:g} m) | "
            f"{', '.join(f'{t:.5f}' for t in targets)} |")
        if s.depths:
            lines.insert(lines.index("| quantity | value |") + 2,
                         f"| depths H (one cell and batch each) | "
                         f"{', '.join(f'{h:g}' for h in s.depths)} m |")
        lines += ["", "## Conditions", "",
                  "The confirmation rows above are the condition furthest from its target.", "",
                  *_conditions_table(result)]
    law = "R^(2/3) S_f^(1/2) / V" if s.objective == "friction_n" else "R^(2/3) S^(1/2) / V"
    moved = "| k_s (mm) |" if wall else "| e (mm) | s (mm) |"
    slopes = "| dn/dk_s (1/m) |" if wall else "| dn/de (1/m) | dn/ds (1/m) |"
    header = (f"| iter {moved} n (steered) | ± (s.e.) | ± (95 %) | replicas' n "
              "| regimes | error | n (bed slope) | V (m/s) "
              f"| H (m) | S_f | steady | cavities (exchange, 1/s) {slopes} gradient | wall (s) |")
    lines += ["", f"Bounds: {s.bounds_text(result.control)}; "
              f"optimised: {', '.join(s.optimise)}; gradient: {s.gradient}; tolerance "
              f"{s.tolerance:.0%}; iterates steer by {s.objective} ({law}).", "",
              "## History", "",
              *(["Each row is the condition furthest from its target at that iterate; "
                 "each condition's iterates follow the table.", ""]
                if result.history and result.history[0].conditions else []),
              header, "|" + "---|" * (header.count("|") - 1)]
    lines += _history_rows(result, wall)
    if transfer is not None:
        lines += transfer_markdown(transfer, layout_file, wall)
    return "\n".join(lines) + "\n"


def _confirmation_rows(c: Confirmation) -> list[str]:
    """The confirmation's rows of the markdown's table (``confirmation_summary``)."""
    count = c.replicas
    lines = [
        f"| confirmed n (mean of {count} fresh start{'s' * (count > 1)}; bed slope) | "
        f"{c.manning_n:.5f} ({c.relative_error:+.2%} from the target) |",
        f"| its 95 % interval | {_interval_cell(c)} |",
        f"| confirmation replicas: n (regime) | {_replicas_cell(c)} |",
        f"| confirmation regime verdict | {c.regime_verdict} |",
        f"| confirmation n with the energy slope S_f | {c.friction_n:.5f} |",
        f"| confirmation V, H, S_f | {c.bulk_velocity:.4f} m/s, {c.depth:.4f} m, "
        f"{c.energy_slope:.5f} |",
        f"| confirmation steady | {c.steady} (V drift {c.velocity_drift:.2%}) |",
        f"| confirmation free surface / volume depth | {c.dilation:.3f} |",
    ]
    if c.profile_shape:
        lines.append(f"| confirmation profile verdict | {c.profile_shape} "
                     f"({c.profile_verdict_reasons}) |")
    if c.cavity_regime:
        lines.append(f"| confirmation cavity regime | {_cavity_cell(c)} |")
    for k, r in enumerate(c.rounds, 1):   # confirmations before the last
        lines.append(f"| earlier confirmation {k} (then a Newton step on ln n) | k_s = "
                     f"{r.wall_roughness * 1e3:.4g} mm: n = {r.manning_n:.5f} "
                     f"({r.relative_error:+.2%}), V = {r.bulk_velocity:.4f} m/s |")
    return lines


def _history_rows(result: Result, wall: bool) -> list[str]:
    """The markdown's history: a row per iterate (what moved: k_s when ``wall``, else e and
    s), then with several conditions each condition's iterates."""
    lines = []
    for it in result.history:
        at = (f"{it.wall_roughness * 1e3:.4g}" if wall else
              f"{it.elevation * 1e3:.3f} | {it.spacing * 1e3:.3f}")
        slope = (f"{it.dn_dks:.4g}" if wall else   # "± 95 %" with the replicas' adjoint
                 f"{it.dn_de:.4g}{gradient_band(it.dn_de_half_width)} | "
                 f"{it.dn_ds:.4g}{gradient_band(it.dn_ds_half_width)}")
        lines.append(
            f"| {it.iteration} | {at} | "
            f"{it.manning_n:.5f} | {it.n_error:.1%} | {it.n_half_width:.1%} | "
            f"{' '.join(f'{v:.4f}' for v in it.replica_n) or '-'} | "
            f"{it.regime_verdict or '-'} | {it.relative_error:+.2%} | "
            f"{it.uniform_n:.5f} | "
            f"{it.bulk_velocity:.4f} | "
            f"{it.depth:.4f} | {it.energy_slope:.5f} | {'runaway' if it.runaway else it.steady}"
            f" | {it.cavity_regime or '-'} ({it.cavity_exchange_rate:.3g}) | {slope} | "
            f"{it.gradient_source} | {it.wall_seconds:.0f} |")
    if result.history and result.history[0].conditions:
        # a depth list: H per condition
        depths = all(c.depth is not None for c in result.history[0].conditions)
        each = (f"| iter |{' H (m) |' * depths} S | target n | n (steered) | ± (95 %) | "
                "error | V (m/s) | regimes |")
        lines += ["", "### Each condition's iterates", "", each,
                  "|" + "---|" * (each.count("|") - 1)]
        for it in result.history:
            for c in it.conditions:
                depth = f" {c.depth:g} |" if depths else ""
                lines.append(
                    f"| {it.iteration} |{depth} {c.slope:g} | {c.target_n:.5f} | "
                    f"{c.manning_n:.5f} | {c.half_width:.1%} | {c.error:+.2%} | "
                    f"{c.bulk_velocity:.4f} | {c.verdict or '-'} |")
    return lines


def _conditions_table(result: Result) -> list[str]:
    """Each condition's last iterate and confirmation (n with its 95 % interval), and
    whether it confirms, as markdown rows."""
    last = result.history[-1] if result.history else None
    rows = ["| H (m) | S | target n | last iterate n | confirmed n (fresh starts) | 95 % "
            "interval | from the target | replicas' n (regime) | verdict | confirms |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for k, c in enumerate(result.conditions):
        problems = confirmation_problems(c, result.settings.tolerance)
        iterate = (f"{last.conditions[k].manning_n:.5f} ({last.conditions[k].error:+.2%})"
                   if last is not None and len(last.conditions) > k else "-")
        rows.append(f"| {c.condition_depth:g} | {c.slope:g} | "
                    f"{c.target_n:.5f} | "
                    f"{iterate} | "
                    f"{c.manning_n:.5f} | {_interval_cell(c)} | {c.relative_error:+.2%} | "
                    f"{_replicas_cell(c)} | {c.regime_verdict} | "
                    f"{'yes' if not problems else 'no: ' + '; '.join(problems)} |")
    return rows


def _interval_cell(c: Confirmation) -> str:
    """The confirmation's 95 % interval, for the table ("-": none measured)."""
    if math.isnan(c.half_width) and not c.interval_source:
        return "-"
    source = {"replicas": "between replicas", "window": "within windows"}.get(
        c.interval_source, "unknown")
    return (f"[{c.interval_low:.5f}, {c.interval_high:.5f}] (± "
            f"{c.relative_half_width:.1%}; from the spread {source})")


def _replicas_cell(c: Confirmation) -> str:
    """Each confirmation replica's n and cavity regime, for the table."""
    return ", ".join(f"{n:.5f} ({r or '-'})" for n, r in
                     zip(c.replica_n, c.replica_regimes)) or "-"


def _cavity_cell(c: Confirmation) -> str:
    """The cavity regime of a confirmation (its ``SteadyFlow.summary`` columns), for the
    table."""
    if c.cavity_regime == "no cavities":
        return "no cavities"
    bound = "≥ " if c.cavity_residence_bound == "lower bound" else ""
    return (f"{c.cavity_regime}: residence {bound}{c.cavity_residence_time:.3g} s, "
            f"{c.cavity_exchange_rate:.3g} replaced per s "
            f"({c.cavity_exchanges:.2g} per particle over the {c.cavity_window:.3g} s "
            f"window; cavities below {c.cavity_top * 1e3:.3g} mm)")


def plot_convergence(result: Result, path: str, fmt: str = "png") -> None:
    """n per iteration with the target and its tolerance band; what moved (e and s, or k_s
    with the wall control, ``control_series``) on a second panel (``convergence_figure``)."""
    fig = convergence_figure(result)   # matplotlib set to Agg first
    import matplotlib.pyplot as plt

    fig.savefig(path, format=fmt, dpi=120)
    plt.close(fig)


def convergence_figure(result: Result):
    """The convergence plot's figure (``plot_convergence``): its iteration axis in whole
    iterations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    it = np.array([h.iteration for h in result.history])
    n = np.array([h.manning_n for h in result.history])
    target, tol = result.settings.target_n, result.settings.tolerance
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    # each condition's own target
    own = len({c.target_n for c in result.history[0].conditions}) > 1
    if not own:
        ax1.axhspan(target * (1 - tol), target * (1 + tol), color="tab:green", alpha=0.2,
                    label=f"target ± {tol:.0%}")
        ax1.axhline(target, color="tab:green", lw=1)
    if result.history[0].conditions:
        _plot_conditions(ax1, result, it)
    else:
        ax1.plot(it, n, "o-", color="k",
                 label=f"iterate: {result.settings.objective} (steered)")
    if result.settings.objective != "manning_n":
        ax1.plot(it, [h.uniform_n for h in result.history], "x:", color="0.4",
                 label="iterate: n with the bed slope")
    runaway = np.array([h.runaway for h in result.history], dtype=bool)
    if runaway.any():
        ax1.plot(it[runaway], n[runaway], "v", color="tab:orange", ms=9, ls="none",
                 label="no uniform flow (still speeding up)")
    half = np.array([h.n_half_width * h.manning_n for h in result.history])
    if np.any(np.isfinite(half)) and not result.history[0].conditions:
        ax1.errorbar(it, n, yerr=np.where(np.isfinite(half), half, 0.0), fmt="none",
                     ecolor="k", capsize=3, lw=0.8)
    rounds = []   # the confirmations, earlier ones first: (x, n, half-width, k_s in mm)
    if result.confirmation and not result.conditions:
        c = result.confirmation
        rounds = [(it[-1] + 0.15 * (k + 1), r.manning_n, r.half_width,
                   r.wall_roughness * 1e3) for k, r in enumerate(c.rounds)]
        rounds.append((it[-1] + 0.15 * (len(rounds) + 1), c.manning_n,
                       np.nan_to_num(c.half_width), result.wall_roughness * 1e3))
        if len(rounds) > 1:
            x, nc, hc, _ = zip(*rounds[:-1])
            ax1.errorbar(x, nc, yerr=hc, fmt="s", mfc="none", color="tab:red", capsize=4,
                         label="earlier confirmation (then a step)")
        x, nc, hc, _ = rounds[-1]
        ax1.errorbar([x], [nc], yerr=[hc], fmt="s", color="tab:red", capsize=4,
                     label=f"confirmation: {c.replicas} fresh start"
                           f"{'s' * (c.replicas > 1)} (95 %)")
    ax1.set_ylabel("Manning n (s/m$^{1/3}$)")
    ax1.legend(fontsize=8)
    ax1.set_title("Roughness calibration")
    ylabel, series = control_series(result)
    for label, marker, values in series:
        ax2.plot(it, values, marker, label=label)
    if len(rounds) > 1 and moved_wall(result):   # where the confirmations stood
        ax2.plot([r[0] for r in rounds], [r[3] for r in rounds], "s--", color="tab:red",
                 mfc="none", label="k_s of each confirmation")
    ax2.set_xlabel("iteration")
    # whole iterations on the axis, even for one iterate (MaxNLocator falls back to
    # fractional ticks when the view holds fewer integers than min_n_ticks), with room for
    # the confirmations beside the last (each condition's, or the rounds')
    right = it[-1] + 0.5 + (0.1 * len(result.conditions) if result.conditions else 0.0)
    if rounds:
        right = max(right, rounds[-1][0] + 0.35)
    ax2.set_xlim(it[0] - 0.5, right)
    ax2.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))
    ax2.set_ylabel(ylabel)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _plot_conditions(ax, result: Result, it) -> None:
    """Each condition's iterates (n +- 95 %) and confirmation on ``ax``."""
    colours = ["tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:cyan", "tab:olive"]
    first = result.history[0].conditions
    targets = [c.target_n for c in first]
    for k, c in enumerate(first):
        colour, label = colours[k % len(colours)], condition_label(c.slope, c.depth)
        n = np.array([h.conditions[k].manning_n for h in result.history])
        half = np.array([h.conditions[k].half_width for h in result.history]) * n
        ax.errorbar(it, n, yerr=np.where(np.isfinite(half), half, 0.0), fmt="o-",
                    color=colour, capsize=3, lw=1, label=f"iterate at {label}")
        if len(set(targets)) > 1:   # targets differ: each its own band
            t, tol = targets[k], result.settings.tolerance
            ax.axhspan(t * (1 - tol), t * (1 + tol), color=colour, alpha=0.1)
            ax.axhline(t, color=colour, lw=1, ls="--", label=f"target at {label} ± {tol:.0%}")
        if len(result.conditions) > k:
            c = result.conditions[k]
            ax.errorbar([it[-1] + 0.15 + 0.1 * k], [c.manning_n],
                        yerr=[np.nan_to_num(c.half_width)], fmt="s",
                        color=colour, capsize=4, mec="k",
                        label=f"confirmation at {label} (95 %)")


def _history(history: list[Iterate]) -> dict:
    """Field -> values of the iterates in the reports' flat layout (``Iterate.flat``: the
    condition_* fields only with several conditions, so that one condition's report is as
    it was)."""
    flats = [h.flat() for h in history]
    names = list(flats[0]) if flats else [n for n in Iterate._fields if n != "conditions"]
    return {name: [f[name] for f in flats] for name in names}


def _provenance(settings, config_text: str, overrides, versions: dict | None,
                made: dict) -> dict:
    """The HDF5 attributes that say what produced a report: the settings, config and
    overrides, the package versions, and ``made`` (``io.provenance.origin``: the code's
    commit, the command line and when it was written)."""
    return dict(settings=json.dumps(_clean(dataclasses.asdict(settings))),
                config=config_text, overrides=json.dumps(list(overrides)),
                versions=json.dumps(versions or {}), **made)


def write_progress(output: str, settings, history: list[Iterate], resume: dict, *,
                   config_text: str = "", overrides=(), versions: dict | None = None) -> str:
    """STEM.h5 of an unfinished calibration: the iterates so far and what ``--resume``
    continues from (see ``io.calibration_report``); returns its path."""
    path = report_paths(output)[0]
    attrs = dict(_provenance(settings, config_text, overrides, versions, origin()),
                 status=f"{IN_PROGRESS}: {len(history)} iterates finished",
                 target_n=settings.target_n)
    write_report_file(path, attrs, _history(history), resume=resume)
    return path


def hdf5_attrs(values: dict) -> dict:
    """``values`` (a confirmation's numbers) as HDF5 attributes can hold them: a list of
    strings joined by commas, a list of dicts (the earlier confirmation ``rounds``) as JSON
    text; numbers and lists of numbers as they are."""
    def attr(v):
        if isinstance(v, list) and v and isinstance(v[0], str):
            return ",".join(v)
        if isinstance(v, list) and v and isinstance(v[0], dict):
            return json.dumps(v)
        return v

    return {k: attr(v) for k, v in values.items()}


def _write_layout(paths: list[str], transfer: dict) -> list[str]:
    """STEM_layout.csv (``paths[-1]``) of the block's rows; rows calibrated down to e = 0
    raise nothing: no file (an earlier report's, checked replaceable, removed), and the
    paths without it."""
    if transfer["rows"] is not None:
        write_layout_csv(paths[-1], transfer)
        return paths
    if os.path.exists(paths[-1]):
        os.remove(paths[-1])
    return paths[:-1]


def write_report(result: Result, output: str, *, case, config_text: str = "", overrides=(),
                 versions: dict | None = None, pdf: bool = False) -> list[str]:
    """Write the report files for ``output`` (``STEM.h5`` etc.; with ``pdf`` also
    ``STEM_convergence.pdf``; when rows moved ``STEM_layout.csv``), the transfer block of
    ``case`` (the calibrated cell, ``result_transfer``) in the JSON and the markdown;
    returns their paths."""
    layout = not moved_wall(result)
    paths = report_paths(output, pdf, layout)
    made = origin()   # the code's commit and the command, in the JSON and the HDF5 alike
    transfer = result_transfer(result, case)
    data = dict(_clean(result.as_dict()), transfer=_clean(transfer), provenance=made)
    attrs = dict(_provenance(result.settings, config_text, overrides, versions, made),
                 target_n=result.settings.target_n, achieved_n=result.achieved_n,
                 converged=result.converged, status=result.status,
                 **{k: v for k, v in result.layout_dict().items()
                    if k in ("rows", "elevation", "spacing") and v is not None},
                 control=result.control, wall_roughness=result.wall_roughness,
                 wall_seconds=result.wall_seconds)
    if result.reachable is not None:
        attrs.update(reachable_low=result.reachable[0], reachable_high=result.reachable[1])
    if result.confirmation:
        c = result.confirmation
        attrs.update(confirmed_n=c.manning_n, confirmation_error=c.relative_error,
                     confirmed_half_width=c.half_width)
    confirmation = hdf5_attrs(result.confirmation.as_dict() if result.confirmation else {})
    conditions = [hdf5_attrs(c.as_dict()) for c in result.conditions]
    final = (None if result.flow is None else result.flow.state) if not result.depth_flows \
        else {f"depth_{k}": (h, f.state) for k, (h, f) in
              enumerate(zip(result.settings.depths, result.depth_flows))}
    write_report_file(paths[0], attrs, _history(result.history),
                      confirmation=confirmation, conditions=conditions, final_state=final)
    write_text(paths[1], json.dumps(data, indent=2) + "\n")
    if layout:
        paths = _write_layout(paths, transfer)
    layout_file = paths[-1] if paths[-1].endswith(LAYOUT_SUFFIX) else None
    write_text(paths[2], markdown(result, transfer,
                                  layout_file and os.path.basename(layout_file)))
    for path, fmt in zip(paths[3:3 + pdf + 1], ("png", "pdf")):
        with replacing(path) as partial:
            plot_convergence(result, partial, fmt)
    return paths
