"""Engine benchmark: particle-steps per second, peak memory, and the cost of a gradient.

    python benchmarks/bench_engine.py            # all cases, each in its own process
    python benchmarks/bench_engine.py poiseuille # one case: poiseuille | poiseuille_h13 | box3d | gradient

Cases:
  poiseuille      2D body-force Poiseuille channel, 0.4 m x 1.0 m of fluid at dx = 0.0167 m
                  (1,440 fluid + 144 wall = 1,584 particles, three wall layers each side),
                  float32, 10,000 steps END TO END: case setup, compilation and the run
                  (the figure JAX-SPH's 71.5 s is compared with). Default h = 1.5 dx.
  poiseuille_h13  the same with h = 1.3 dx (fewer neighbours, as JAX-SPH-like setups use).
  box3d           3D periodic box of 97,336 particles (46^3), float32, 20 timed steps after
                  a compiled warm-up chunk.
  gradient        jax.grad of the fluid momentum after K = 200 steps of the Poiseuille case
                  with respect to all Params, against the forward run of the same K steps
                  in the same process (both compiled first); nonfinite_gradient_fields
                  lists the Params fields whose gradient is NaN or inf (none expected).

``SPHKS_CPU_THREADS=1 python benchmarks/bench_engine.py ...`` runs XLA on one CPU thread
(README, "Performance notes"); each result records ``cpu_threads``.
The end-to-end cases run with the persistent compilation cache off (a cold start), and
the default case once more with the sphks command's cache warm (a second process).
Each case runs in a fresh subprocess so that its peak resident memory (ru_maxrss) is
its own. One pass over the neighbour pairs per step: force evaluations per second equal
steps per second.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time


def _peak_rss_mib() -> float:
    """Peak resident memory of this process (MiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def poiseuille(smoothing_ratio=1.5, n_steps=10_000, chunk=1_000):
    started = time.perf_counter()
    import sphks
    sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, as the command
    import jax
    from sphks import _compilation_cache
    from sphks.driver import run

    imported = time.perf_counter()
    cache = _compilation_cache.enable()  # as the sphks command does; SPHKS_COMPILATION_CACHE

    case = sphks.poiseuille(channel_width=1.0, length=0.4, spacing=0.0167, body_force=0.8,
                            model=sphks.Model(wall="no_slip", viscosity="laminar"),
                            options=sphks.PhysicsOptions(kinematic_viscosity=0.1,
                                                         smoothing_ratio=smoothing_ratio))
    state, nbrs, reallocations = run(case, n_steps // chunk, chunk)
    jax.block_until_ready(state.position)
    wall = time.perf_counter() - started
    after_import = time.perf_counter() - imported
    n = case.n_fluid + case.n_boundary
    return dict(case=f"poiseuille 2D h={smoothing_ratio}dx", particles=n, fluid=case.n_fluid,
                compilation_cache=cache, cpu_threads=os.environ.get("PJRT_NPROC", "all"),
                steps=n_steps, seconds_end_to_end=wall, seconds_import=imported - started,
                seconds_setup_compile_run=after_import,
                particle_steps_per_s=n * n_steps / wall,
                particle_steps_per_s_after_import=n * n_steps / after_import,
                fluid_particle_steps_per_s=case.n_fluid * n_steps / wall,
                force_evaluations_per_s=n_steps / wall, neighbours_per_particle=nbrs.max_occupancy,
                reallocations=reallocations, simulated_time_s=float(state.time),
                centreline_velocity=float(abs(state.velocity[:, 0]).max()),
                peak_rss_mib=_peak_rss_mib())


def box3d(n_steps=20):
    import sphks
    sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, as the command
    import jax
    from sphks.driver import advance_fn

    case = sphks.periodic_box(dimension=3, side=0.46, spacing=0.01, velocity_amplitude=0.5,
                              model=sphks.Model(dimension=3, viscosity="artificial"),
                              options=sphks.PhysicsOptions(alpha=0.05))
    sim = sphks.make_simulation(case)
    nbrs = sim.allocate(case.state, case.params)
    state = jax.jit(sim.init)(case.state, nbrs, case.params)
    advance = jax.jit(advance_fn(sim, n_steps))
    compile_started = time.perf_counter()
    warm, warm_nbrs = advance(state, nbrs, case.params)
    jax.block_until_ready(warm.position)
    compile_and_first = time.perf_counter() - compile_started
    started = time.perf_counter()
    final, final_nbrs = advance(warm, warm_nbrs, case.params)
    jax.block_until_ready(final.position)
    wall = time.perf_counter() - started
    assert not bool(final_nbrs.did_buffer_overflow)
    return dict(case="periodic box 3D", particles=case.n_fluid, steps=n_steps, seconds=wall,
                cpu_threads=os.environ.get("PJRT_NPROC", "all"),
                compile_and_first_chunk_s=compile_and_first,
                particle_steps_per_s=case.n_fluid * n_steps / wall,
                force_evaluations_per_s=n_steps / wall,
                neighbours_per_particle=nbrs.max_occupancy, peak_rss_mib=_peak_rss_mib())


def gradient(k_steps=200):
    import sphks
    sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, as the command
    import jax
    import jax.numpy as jnp
    from sphks.driver import advance_fn

    case = sphks.poiseuille(channel_width=1.0, length=0.4, spacing=0.0167, body_force=0.8,
                            model=sphks.Model(wall="no_slip", viscosity="laminar"),
                            options=sphks.PhysicsOptions(kinematic_viscosity=0.1))
    sim = sphks.make_simulation(case)
    nbrs = sim.allocate(case.state, case.params, extra_capacity=4)
    advance = advance_fn(sim, k_steps)

    def momentum(params):
        state, _ = advance(sim.init(case.state, nbrs, params), nbrs, params)
        return jnp.sum(state.mass * state.velocity[:, 0])

    forward = jax.jit(momentum)
    backward = jax.jit(jax.grad(momentum))

    def timed(fn, repeats=3):
        jax.block_until_ready(fn(case.params))
        started = time.perf_counter()
        for _ in range(repeats):
            out = fn(case.params)
        jax.block_until_ready(out)
        return (time.perf_counter() - started) / repeats

    t_forward = timed(forward)
    rss_forward = _peak_rss_mib()
    t_gradient = timed(backward)
    paths, _ = jax.tree_util.tree_flatten_with_path(backward(case.params))
    nonfinite = [jax.tree_util.keystr(path).lstrip(".") for path, leaf in paths
                 if not bool(jnp.all(jnp.isfinite(leaf)))]
    return dict(case=f"gradient through {k_steps} steps (poiseuille 2D)",
                particles=case.n_fluid + case.n_boundary, forward_s=t_forward,
                nonfinite_gradient_fields=nonfinite,
                gradient_s=t_gradient, gradient_over_forward=t_gradient / t_forward,
                peak_rss_after_forward_mib=rss_forward, peak_rss_mib=_peak_rss_mib())


CASES = {"poiseuille": poiseuille, "poiseuille_h13": lambda: poiseuille(1.3),
         "box3d": box3d, "gradient": gradient}


def main(argv):
    if argv:
        print(json.dumps(CASES[argv[0]]()))
        return
    import sphks  # noqa: F401
    import jax

    header = dict(machine=platform.processor() or platform.machine(), python=platform.python_version(),
                  jax=jax.__version__, devices=str(jax.devices()), date=time.strftime("%Y-%m-%d"))
    print(json.dumps(header))
    import tempfile

    cache = tempfile.mkdtemp(prefix="sphks-bench-cache-")
    runs = [(name, "0", name) for name in CASES]
    # the sphks command's persistent compilation cache: a first process fills it, the
    # second (reported) finds every program compiled
    runs += [("poiseuille", cache, None), ("poiseuille", cache, "poiseuille, warm cache")]
    for name, cache_setting, label in runs:
        env = dict(os.environ, SPHKS_COMPILATION_CACHE=cache_setting)
        out = subprocess.run([sys.executable, __file__, name], capture_output=True, text=True,
                             env=env)
        if label is None:
            continue
        if out.returncode != 0:
            print(json.dumps(dict(case=label, error=out.stderr[-2000:])))
        else:
            print(out.stdout.strip().splitlines()[-1])
        sys.stdout.flush()


if __name__ == "__main__":
    main(sys.argv[1:])
