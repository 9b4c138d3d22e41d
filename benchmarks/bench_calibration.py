"""Calibration benchmark: the adjoint window's cost and memory, and the quick calibration.

    python benchmarks/bench_calibration.py            # gradient windows, then the quick calibration
    python benchmarks/bench_calibration.py gradient   # only the gradient windows
    python benchmarks/bench_calibration.py differences  # batched finite-difference sides
    python benchmarks/bench_calibration.py quick      # only `sphks calibrate configs/quick.toml`
    python benchmarks/bench_calibration.py ensemble   # B replicas as one batch against one
    python benchmarks/bench_calibration.py spread B   # B replicas' n at the reference layout
    python benchmarks/bench_calibration.py chunks     # B = 1, 2, 6 replicas' cost per chunk

gradient: on the quick cell (configs/quick.toml, 188 particles, float32), for windows of
K = 100 .. 1600 steps: wall time of one reverse-mode window (value and gradient of the
window's mean drag with respect to e, s, D, lambda) against one forward window of the same
K in the same process (both compiled first, best of 3), and the compiled programs'
temporary memory (XLA's memory analysis) of the checkpointed adjoint (a checkpoint every
20 steps) against plain reverse mode through the same scan.

differences: the calibrator's four central-difference sides one by one against one vmapped
batch (``SteadyRunner.measure_batch``), same process.

quick: the wall time of the README's main command, end to end, in a subprocess.

ensemble: B = 1, 4, 8, 16 replicas of the quick cell (``calibration.ensemble.replicas``,
seed 0, from the cell's initial particles) as one batch (``SteadyRunner.measure_batch``)
against one replica alone (a batch of one), same process: particle-steps per
second, wall time per steady measurement (after a first, compiling call of each B), and
the 95 % half-width of the bed-slope n (``ensemble.summarise``) with the half-width reached
per minute of wall time (half-width x sqrt(wall minutes): the width one minute of such runs
would give, the spread shrinking as 1/sqrt(cost)). Windows are short (SPIN_UP, AVERAGE) so
that the benchmark fits a shared machine; the calibrator's are longer.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
QUICK = os.path.join(HERE, "..", "configs", "quick.toml")


def _best(fn, repeats=3):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def gradient(windows=(100, 200, 400, 800, 1600), checkpoint=20):
    import sphks
    sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, as the command
    import jax

    from sphks.calibration import layout_cell
    from sphks.calibration.gradient import bed_drag_fn, controls_at
    from sphks.config import build_case, load
    from sphks.driver import advance_fn, run
    from sphks.step import make_simulation

    cfg, _ = load(QUICK)
    case = build_case(cfg, variable_box=True)
    cell = layout_cell(case)
    sim = make_simulation(case)
    state, nbrs, _ = run(case, 4, 250, sim=sim)  # a flowing state
    params = case.params
    controls = controls_at(cell.reference, params)
    rows = []
    for k in windows:
        forward = jax.jit(advance_fn(sim, k))
        adjoint = jax.jit(jax.value_and_grad(
            lambda c, s, n, k=k: bed_drag_fn(sim, cell, k, checkpoint)(
                c, s, cell.reference, n, params), has_aux=True))
        plain = jax.jit(jax.value_and_grad(
            lambda c, s, n, k=k: bed_drag_fn(sim, cell, k, k)(
                c, s, cell.reference, n, params), has_aux=True))
        jax.block_until_ready(forward(state, nbrs, params))
        jax.block_until_ready(adjoint(controls, state, nbrs))
        t_forward = _best(lambda: jax.block_until_ready(forward(state, nbrs, params)))
        t_adjoint = _best(lambda: jax.block_until_ready(adjoint(controls, state, nbrs)))
        mem = {}
        for name, fn, fargs in (("forward", forward, (state, nbrs, params)),
                                ("adjoint_checkpointed", adjoint, (controls, state, nbrs)),
                                ("adjoint_plain", plain, (controls, state, nbrs))):
            analysis = fn.lower(*fargs).compile().memory_analysis()
            mem[name] = getattr(analysis, "temp_size_in_bytes", float("nan")) / 2**20
        rows.append(dict(window_steps=k, forward_s=t_forward, adjoint_s=t_adjoint,
                         ratio=t_adjoint / t_forward, temp_mib=mem))
        print(json.dumps(rows[-1]), flush=True)
    return dict(case="gradient windows", particles=case.n_fluid + case.n_boundary,
                checkpoint_steps=checkpoint, rows=rows)


def _quick_cell(**runner_options):
    """(config, variable-box case, layout cell, SteadyRunner) of configs/quick.toml, after
    the process settings the command applies (XLA's CPU flags; no compilation cache)."""
    import sphks
    sphks.setup_process(compilation_cache=False)

    from sphks.calibration import layout_cell
    from sphks.calibration.steady import SteadyRunner
    from sphks.config import build_case, load

    cfg, _ = load(QUICK)
    case = build_case(cfg, variable_box=True)
    cell = layout_cell(case)
    runner = SteadyRunner(cell, slope=cfg["geometry"]["slope"],
                          steps_per_chunk=cfg["run"]["steps_per_chunk"], **runner_options)
    return cfg, case, cell, runner


def _alone(runner, state, layout, base, **options):
    """The ``SteadyFlow`` of one trajectory from ``state`` at ``layout``: a batch of one."""
    from sphks.batch import stack

    return runner.measure_batch(stack([state]), [layout], base, **options)[0]


def differences(spin_up=1.0, average=1.0):
    """The four central-difference sides of the quick cell (e +- 1.8 mm, s +- 2.25 mm around
    the reference layout, warm-started from a 2 s flow): one by one with the calibrator's
    compiled batch of one against one vmapped batch of the four (``measure_batch``), first
    call (compiling the batched chunk) and second call, same process."""
    cfg, case, cell, runner = _quick_cell()
    import jax.numpy as jnp

    from sphks.batch import stack
    from sphks.geometry.roughness import RoughnessLayout

    base = case.params
    flow = _alone(runner, case.state, cell.reference, base, spin_up=2.0, average=0.5)
    e0, s0 = float(cell.reference.elevation), float(cell.reference.spacing)
    sides = [(e0 - 0.0018, s0), (e0 + 0.0018, s0), (e0, s0 - 0.00225), (e0, s0 + 0.00225)]
    layouts = [RoughnessLayout(jnp.asarray(e, case.dtype), jnp.asarray(sp, case.dtype))
               for e, sp in sides]
    starts = [cell.restretch(flow.state, cell.reference, lay) for lay in layouts]
    t0 = time.perf_counter()
    alone = [_alone(runner, st, lay, base, spin_up=spin_up, average=average)
             for st, lay in zip(starts, layouts)]
    t_alone = time.perf_counter() - t0
    timings = []
    for _ in range(2):
        t0 = time.perf_counter()
        batch = runner.measure_batch(stack(starts), layouts, base, spin_up=spin_up,
                                     average=average)
        timings.append(time.perf_counter() - t0)
    simulated = sum(f.simulated for f in alone)
    batch_simulated = sum(f.simulated for f in batch)   # windows extend for the whole batch
    return dict(case="finite-difference sides, quick cell", particles=case.n_fluid
                + case.n_boundary, sides=len(sides), seconds_of_flow_per_side=simulated / 4,
                batched_seconds_of_flow_per_side=batch_simulated / 4,
                one_by_one_s=t_alone, batched_first_s=timings[0], batched_s=timings[1],
                speedup=t_alone / timings[1],
                flow_seconds_per_wall_second=dict(one_by_one=simulated / t_alone,
                                                  batched=batch_simulated / timings[1]),
                max_n_difference=max(abs(a.friction_n - b.friction_n) / a.friction_n
                                     for a, b in zip(alone, batch)))


def ensemble(sizes=(1, 4, 8, 16), spin_up=0.5, average=0.5):
    cfg, case, cell, runner = _quick_cell(max_extensions=0)
    import jax.numpy as jnp
    import numpy as np

    from sphks.calibration.ensemble import replicas, summarise

    base, layout = case.params, cell.reference
    spacing, length = float(case.info.spacing), float(cell.reference_length)
    _alone(runner, case.state, layout, base, spin_up=0.0, average=0.05)   # compiles B = 1
    t0 = time.perf_counter()
    alone = _alone(runner, case.state, layout, base, spin_up=spin_up, average=average)
    t_alone = time.perf_counter() - t0
    steps = alone.simulated / float(case.params.dt)
    rows = [dict(replicas=1, mode="alone", wall_s=t_alone,
                 particle_steps_per_s=steps * case.n_fluid / t_alone, n=alone.manning_n)]
    print(json.dumps(rows[-1]), flush=True)
    for b in sizes:
        states = replicas(case.state, b, seed=0, spacing=spacing, length=length)
        t0 = time.perf_counter()
        runner.measure_batch(states, [layout] * b, base, spin_up=0.0, average=0.05)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        flows = runner.measure_batch(states, [layout] * b, base, spin_up=spin_up,
                                     average=average)
        wall = time.perf_counter() - t0
        stats = summarise([f.manning_n for f in flows], [f.manning_error for f in flows])
        steps = flows[0].simulated / float(case.params.dt)
        rows.append(dict(replicas=b, mode="batch", first_call_s=first, wall_s=wall,
                         wall_vs_one_alone=wall / t_alone,
                         particle_steps_per_s=b * steps * case.n_fluid / wall,
                         mean_n=stats.mean, half_width=stats.half_width,
                         relative_half_width=stats.relative_half_width,
                         interval_source=stats.source,
                         half_width_at_one_minute=stats.relative_half_width
                         * float(np.sqrt(wall / 60.0))))
        print(json.dumps(rows[-1]), flush=True)
    return dict(case="ensemble of the quick cell", fluid=case.n_fluid, spin_up_s=spin_up,
                average_s=average, rows=rows, load_average=os.getloadavg())


def chunks(sizes=(1, 2, 6)):
    """Cost per chunk of B replicas as one ``measure_batch`` against one replica through
    ``SteadyRunner.relax_batch`` (a batch of one), same process: each B timed over one call
    of 8 spin-up chunks and one window chunk after a first, compiling call, its list
    allocations and any recompile they cause included, as in a calibration (a window
    extended while the flow drifts makes a row's per-chunk time an upper bound)."""
    cfg, case, cell, runner = _quick_cell()
    from sphks.batch import stack
    from sphks.calibration.ensemble import replicas

    particles = case.n_fluid + case.n_boundary
    chunk_steps = runner.steps_per_chunk
    state = runner.relax_batch(stack([case.state]), [cell.reference], case.params)  # compiles
    t0 = time.perf_counter()
    runner.relax_batch(state, [cell.reference], case.params, chunks=8)
    single = (time.perf_counter() - t0) / 8
    rows = [dict(replicas=1, mode="single", ms_per_chunk=1e3 * single,
                 particle_steps_per_s=particles * chunk_steps / single)]
    spacing, length = float(case.info.spacing), float(cell.reference_length)
    for b in sizes:
        states = replicas(case.state, b, seed=0, spacing=spacing, length=length)
        one = chunk_steps * runner.dt
        runner.measure_batch(states, [cell.reference] * b, case.params, spin_up=one, average=one)
        t0 = time.perf_counter()
        runner.measure_batch(states, [cell.reference] * b, case.params, spin_up=8 * one,
                             average=one)
        batch = (time.perf_counter() - t0) / 9
        rows.append(dict(replicas=b, mode="batch", ms_per_chunk=1e3 * batch,
                         x_single=batch / single,
                         particle_steps_per_s=b * particles * chunk_steps / batch))
    return dict(case="quick cell, B replicas per chunk", rows=rows)


def spread(count=6, spin_up=3.0, average=3.0, seed=1, v0=0.7):
    """The spread of ``count`` replicas' n at the quick cell's reference layout (e = 8 mm,
    s = 40 mm): from the cell's initial particles moving at ``v0`` m/s, ``spin_up`` s, then a
    window of ``average`` s extended (up to 3 times) while any replica drifts, as the
    calibrator's first iterate measures; the ensemble of the bed-slope n and of n_f
    (``ensemble.summarise``), each replica's regime and the verdict. (docs/calibration_log.md's
    4- and 6-replica measurements of 2026-12-21 ran this with a script of the same steps.)"""
    cfg, case, cell, runner = _quick_cell()
    from sphks.calibration.ensemble import regime_verdict, replicas, summarise
    from sphks.geometry.cell import moving_at

    states = replicas(moving_at(case.state, v0), count, seed=seed,
                      spacing=float(case.info.spacing), length=float(cell.reference_length))
    t0 = time.perf_counter()
    flows = runner.measure_batch(states, [cell.reference] * count, case.params,
                                 spin_up=spin_up, average=average)
    wall = time.perf_counter() - t0
    n = summarise([f.manning_n for f in flows], [f.manning_error for f in flows])
    nf = summarise([f.friction_n for f in flows], [f.friction_error for f in flows])
    regimes = [f.cavity.regime for f in flows]
    return dict(case="replica spread, quick cell at its reference layout", replicas=count,
                seed=seed, wall_s=wall, simulated_s=flows[0].simulated,
                manning_n=list(n.values), mean_n=n.mean, half_width=n.half_width,
                relative_half_width=n.relative_half_width, source=n.source,
                friction_n=list(nf.values), friction_relative_half_width=nf.relative_half_width,
                friction_source=nf.source, regimes=regimes, steady=[f.steady for f in flows],
                verdict=regime_verdict(regimes, n.values, [f.manning_error for f in flows]),
                load_average=os.getloadavg())


def quick():
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "sphks.cli", "calibrate", QUICK, "--quiet",
                           "-o", os.path.join(HERE, "quick_calibration_bench.h5")],
                          capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    for suffix in (".h5", ".json", ".md", "_convergence.png"):
        path = os.path.join(HERE, "quick_calibration_bench" + suffix)
        if suffix == ".json" and os.path.exists(path):
            with open(path) as f:
                report = json.load(f)
        if os.path.exists(path):
            os.remove(path)
    return dict(case="quick calibration end to end", exit=proc.returncode, seconds=seconds,
                iterations=len(report["history"]), achieved_n=report["achieved_n"],
                confirmed_n=report["confirmation"].get("manning_n"), status=report["status"])


def main():
    if sys.argv[1:2] == ["spread"]:
        print(json.dumps(spread(*(int(a) for a in sys.argv[2:3])), indent=1))
        return
    which = sys.argv[1:] or ["gradient", "differences", "quick"]
    out = dict(machine=f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
               python=platform.python_version(), date=time.strftime("%Y-%m-%d"))
    for name in which:
        out[name] = {"gradient": gradient, "differences": differences, "quick": quick,
                     "ensemble": ensemble, "chunks": chunks}[name]()
        print(json.dumps(out[name]), flush=True)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
