"""Atlas benchmark: the atlas's own batches of B members against one member alone.

    python benchmarks/bench_atlas.py [--batches 1 2 4 8 16] [--spin-up 0.5] [--average 0.5]

The quick cell (configs/quick.toml: 0.16 m x 0.1 m, h_f = 0.01 m, 188 particles) at the
atlas's grid of that config; every B runs ``DepthCell.run`` (the rows' ramp, the spin-up,
the window: what ``sphks atlas`` runs per batch, host work and guards included) on B members
of the grid, once to compile, then timed, in the same process. Reports member
particle-steps per second (B x particles x steps / wall s) and its ratio to B = 1, beside
DualSPHysics's 1.32e6 particle-steps/s on its 2D dam break (the same 2-core machine,
2026-12-18, benchmarks/RESULTS.md).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time

HERE = os.path.dirname(os.path.abspath(__file__))
DUALSPHYSICS = 1.32e6   # particle-steps/s, its 2D dam break on this machine's 2 cores


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    parser.add_argument("--spin-up", type=float, default=0.5)
    parser.add_argument("--average", type=float, default=0.5)
    parser.add_argument("--config", default=os.path.join(HERE, "..", "configs", "quick.toml"))
    args = parser.parse_args()

    import sphks
    sphks.setup_process(compilation_cache=False)
    import jax

    from sphks.atlas.grid import cell_config, members_of, points_of
    from sphks.atlas.job import _calibration
    from sphks.atlas.run import DepthCell
    from sphks.config import atlas_settings, load
    from sphks.driver import Guards

    overrides = [f"atlas.spin_up={args.spin_up}", f"atlas.average={args.average}",
                 "atlas.max_extensions=0", "atlas.ramp_time=0.1", "calibration.replicas=1"]
    cfg, _ = load(args.config, overrides)
    settings = atlas_settings(cfg)
    points = points_of(settings)
    members = members_of(settings, points, 1)
    rows = []
    for b in args.batches:
        cell = DepthCell(cell_config(cfg, settings, settings.depth[0]), settings,
                         _calibration(cfg), Guards())
        batch = members[:b]
        cell.run(batch, points, b)   # compile (and a first run)
        t0 = time.perf_counter()
        records = cell.run(batch, points, b)
        wall = time.perf_counter() - t0
        steps = sum(r["simulated"] for r in records) / b / float(cell.cell.case.params.dt)
        steps += math.ceil(settings.ramp_time / (cell.runner.dt * cell.runner.steps_per_chunk)) \
            * cell.runner.steps_per_chunk
        rate = b * cell.particles * steps / wall
        rows.append(dict(batch=b, particles_per_member=cell.particles, steps=round(steps),
                         wall_s=wall, member_particle_steps_per_s=rate,
                         devices=len(cell.runner.batch.devices_for(b))))
        base = rows[0]["member_particle_steps_per_s"]
        print(f"B = {b:3d}: {wall:7.2f} s, {rate:.3g} member particle-steps/s "
              f"({rate / base:.2f} x one member, {rate / DUALSPHYSICS:.2f} x DualSPHysics)",
              flush=True)
    out = dict(machine=platform.node(), cpus=os.cpu_count(), date=time.strftime("%Y-%m-%d"),
               backend=jax.default_backend(), devices=len(jax.devices()), rows=rows,
               dualsphysics_particle_steps_per_s=DUALSPHYSICS)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
