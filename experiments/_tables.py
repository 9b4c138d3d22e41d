"""The plain CSV and markdown tables the experiment scripts write (one row per dict)."""

from __future__ import annotations

import csv
import json


# the units of the experiments' own columns (the channel table's are sphks.io.table's)
UNITS = {"wall_roughness_mm": "mm", "length": "m", "breadth": "m", "end_time": "s",
         "wall_seconds": "s", "law_velocity": "m/s", "friction_n": "s/m^(1/3)",
         "friction_n_1_2s": "s/m^(1/3)", "law_n": "s/m^(1/3)", "sound_speed": "m/s",
         "energy_slope_ratio": "-", "froude_number": "-", "z": "m", "U": "m/s",
         "dUdz": "1/s", "nu_t_sps": "m^2/s", "nu_t_ml": "m^2/s", "n_fluid": "-",
         "n_boundary": "-", "particles": "-", "dimension": "-"}


def csv_header(columns, units: dict | None = None) -> list[str]:
    """The CSV header of ``columns``: each number's unit in brackets, ``manning_n
    [s/m^(1/3)]`` (docs/files.md "Tables"); ``units`` adds or overrides units."""
    from sphks.io.table import unit_of   # jax: after the script has set up its process

    known = dict(UNITS, **(units or {}))
    return [f"{c} [{known.get(c) or unit_of(c)}]" if known.get(c) or unit_of(c) else c
            for c in columns]


def write_tables(rows: list[dict], columns: tuple[str, ...], stem: str,
                 units: dict | None = None) -> str:
    """STEM.csv (a header with units, ``csv_header``) and STEM.md with ``columns`` (floats to
    4 significant digits in the markdown); returns the markdown."""
    with open(stem + ".csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(csv_header(columns, units))
        writer.writerows([row.get(k, "") for k in columns] for row in rows)
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(row.get(k, "")) for k in columns) + " |" for row in rows]
    table = "\n".join(lines) + "\n"
    with open(stem + ".md", "w") as f:
        f.write(table)
    return table


def write_json(path: str, result: dict, **dump) -> None:
    """``result`` as the JSON file ``path``, with what produced it under "provenance"
    (``sphks.io.provenance.origin()``: the code's commit, the command line, when written);
    ``dump``: ``json.dump``'s keywords (indent, default)."""
    from sphks.io.provenance import origin   # jax: after the script has set up its process

    with open(path, "w") as f:
        json.dump(dict(result, provenance=origin()), f, **dump)


def write_markdown(path: str, lines: list[str]) -> None:
    """Write ``lines`` as the markdown file ``path`` and print them."""
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


def commit_label() -> str:
    """The short commit of the checkout the experiment runs from ("unknown" outside git),
    with "+changes" when its tracked files differ from that commit."""
    import os
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, check=True, cwd=root).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD"], cwd=root).returncode != 0
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + ("+changes" if dirty else "")


def millimetres(metres, spec: str = ".3g") -> str:
    """A length in mm for a markdown cell, "-" where the table leaves it absent (None: ks
    and d outside a log-law verdict)."""
    return "-" if metres is None else format(metres * 1e3, spec)
