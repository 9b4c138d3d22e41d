"""The plain CSV and markdown tables the experiment scripts write (one row per dict)."""

from __future__ import annotations

import csv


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
