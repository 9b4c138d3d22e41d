"""The plain CSV and markdown tables the experiment scripts write (one row per dict)."""

from __future__ import annotations

import csv
import json


def write_tables(rows: list[dict], columns: tuple[str, ...], stem: str) -> str:
    """STEM.csv and STEM.md with ``columns`` (floats to 4 significant digits in the markdown);
    returns the markdown."""
    with open(stem + ".csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows({k: row.get(k, "") for k in columns} for row in rows)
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
