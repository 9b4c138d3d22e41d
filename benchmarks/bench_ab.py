"""A/B of the engine between two source trees, in interleaved processes.

    python benchmarks/bench_ab.py OLD_TREE NEW_TREE [--rounds 3]
    python benchmarks/bench_ab.py OLD_TREE NEW_TREE --same-process [--rounds 9]

Each tree is a folder holding a ``sphks`` package (a ``git archive <commit> sphks``
extracted, or a checkout). Rounds alternate the trees, one fresh process per tree and
round (``PYTHONPATH`` set to the tree), so that both see the same load on a shared
machine; the report gives each tree's medians over its rounds. With ``--same-process``
both packages are imported into one process under other names (their imports are
relative) and their compiled programs timed alternately, chunk by chunk (``--rounds``
alternations of each measurement). The measurements:

  step      the engine benchmark's channel (``bench_engine.py poiseuille``: 2D Poiseuille,
            1,440 fluid + 144 wall particles, no-slip walls, laminar viscosity, float32):
            ms per step, the median of 5 timed chunks of 500 steps after a compiled one;
  gradient  jax.grad of the fluid momentum after 200 steps of the same case with respect
            to all Params (``bench_engine.py gradient``): s, the median of 3 after compiling.

    python benchmarks/bench_ab.py OLD_TREE NEW_TREE --calibration [--rounds 5]

times the calibrator's measurement of one layout instead, in both trees in one process:
``DepthBatch.measure`` of configs/quick_wall.toml's cell (its 2 replicas, and 1) from a fresh
start, 0.5 s of spin-up and 0.5 s of average, after a first compiling call: s per
measurement, each tree's median over the rounds, and the bed-slope n of each replica (the
same numbers in both trees are the behaviour kept).

XLA runs on ``SPHKS_CPU_THREADS`` threads (default here 1: quieter on a shared machine).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time


def measure():
    import sphks  # first: it sets XLA's CPU flags
    import jax
    import jax.numpy as jnp
    from sphks.driver import advance_fn

    case = sphks.poiseuille(channel_width=1.0, length=0.4, spacing=0.0167, body_force=0.8,
                            model=sphks.Model(wall="no_slip", viscosity="laminar"),
                            options=sphks.PhysicsOptions(kinematic_viscosity=0.1))
    sim = sphks.make_simulation(case)
    nbrs = sim.allocate(case.state, case.params, extra_capacity=4)
    state = jax.jit(sim.init)(case.state, nbrs, case.params)
    chunk = 500
    advance = jax.jit(advance_fn(sim, chunk))
    state, nbrs = advance(state, nbrs, case.params)
    jax.block_until_ready(state.position)
    step_ms = []
    for _ in range(5):
        started = time.perf_counter()
        state, nbrs = advance(state, nbrs, case.params)
        jax.block_until_ready(state.position)
        step_ms.append(1e3 * (time.perf_counter() - started) / chunk)

    start_nbrs = sim.allocate(case.state, case.params, extra_capacity=4)
    through = advance_fn(sim, 200)

    def momentum(params):
        final, _ = through(sim.init(case.state, start_nbrs, params), start_nbrs, params)
        return jnp.sum(final.mass * final.velocity[:, 0])

    gradient = jax.jit(jax.grad(momentum))
    jax.block_until_ready(gradient(case.params))
    gradient_s = []
    for _ in range(3):
        started = time.perf_counter()
        jax.block_until_ready(gradient(case.params))
        gradient_s.append(time.perf_counter() - started)
    return dict(sphks=sphks.__file__, step_ms=statistics.median(step_ms), step_ms_all=step_ms,
                gradient_s=statistics.median(gradient_s), gradient_s_all=gradient_s)


def _import_names(trees) -> list[str]:
    """Each tree's ``sphks`` package importable in this process as sphks_ab0, sphks_ab1
    (symbolic links in a temporary folder put on sys.path; their imports are relative)."""
    import tempfile

    folder = tempfile.mkdtemp(prefix="sphks-ab-")
    names = []
    for k, tree in enumerate(trees):
        names.append(f"sphks_ab{k}")
        os.symlink(os.path.join(os.path.abspath(tree), "sphks"), os.path.join(folder, names[-1]))
    sys.path.insert(0, folder)
    return names


def same_process(trees, rounds):
    """Both trees' programs in this process, timed alternately."""
    import importlib

    names = _import_names(trees)
    packages = [importlib.import_module(name) for name in names]
    import jax
    import jax.numpy as jnp

    programs = []
    for sphks in packages:
        driver = importlib.import_module(f"{sphks.__name__}.driver")
        case = sphks.poiseuille(channel_width=1.0, length=0.4, spacing=0.0167, body_force=0.8,
                                model=sphks.Model(wall="no_slip", viscosity="laminar"),
                                options=sphks.PhysicsOptions(kinematic_viscosity=0.1))
        sim = sphks.make_simulation(case)
        nbrs = sim.allocate(case.state, case.params, extra_capacity=4)
        advance = jax.jit(driver.advance_fn(sim, 500))
        through = driver.advance_fn(sim, 200)

        def momentum(params, sim=sim, case=case, nbrs=nbrs, through=through):
            final, _ = through(sim.init(case.state, nbrs, params), nbrs, params)
            return jnp.sum(final.mass * final.velocity[:, 0])

        state = jax.jit(sim.init)(case.state, nbrs, case.params)
        state, chunk_nbrs = jax.block_until_ready(advance(state, nbrs, case.params))
        gradient = jax.jit(jax.grad(momentum))
        jax.block_until_ready(gradient(case.params))
        programs.append(dict(case=case, advance=advance, gradient=gradient, state=state,
                             nbrs=chunk_nbrs, step_ms=[], gradient_s=[]))
    for r in range(rounds):
        for program in programs if r % 2 == 0 else programs[::-1]:
            started = time.perf_counter()
            state, nbrs = program["advance"](program["state"], program["nbrs"],
                                             program["case"].params)
            jax.block_until_ready(state.position)
            program["step_ms"].append(1e3 * (time.perf_counter() - started) / 500)
            program["state"], program["nbrs"] = state, nbrs
        for program in programs if r % 2 == 0 else programs[::-1]:
            started = time.perf_counter()
            jax.block_until_ready(program["gradient"](program["case"].params))
            program["gradient_s"].append(time.perf_counter() - started)
    for tree, program in zip(trees, programs):
        print(json.dumps(dict(tree=tree, same_process=True, rounds=rounds,
                              cpu_threads=os.environ.get("PJRT_NPROC", "all"),
                              step_ms_median=statistics.median(program["step_ms"]),
                              step_ms_all=program["step_ms"],
                              gradient_s_median=statistics.median(program["gradient_s"]),
                              gradient_s_all=program["gradient_s"])))


def _depth_batch(package):
    """The tree's ``DepthBatch`` class (calibration.measure, else calibration.calibrator)."""
    import importlib

    for home in ("measure", "calibrator"):
        try:
            module = importlib.import_module(f"{package.__name__}.calibration.{home}")
        except ImportError:
            continue
        if hasattr(module, "DepthBatch"):
            return module.DepthBatch
    raise SystemExit(f"{package.__file__}: no DepthBatch")


def calibration_measure(trees, rounds):
    """Both trees' ``DepthBatch.measure`` in this process, timed alternately."""
    import dataclasses
    import importlib
    import inspect

    names = _import_names(trees)
    config = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "configs",
                          "quick_wall.toml")
    programs = []
    for name in names:
        package = importlib.import_module(name)
        cfg_module = importlib.import_module(f"{name}.config")
        cell_module = importlib.import_module(f"{name}.geometry.cell")
        settings_module = importlib.import_module(f"{name}.calibration_settings")
        cfg, _ = cfg_module.load(config)
        cell = cell_module.layout_cell(cfg_module.build_case(cfg, variable_box=True))
        base = cfg_module.calibration_settings(cfg)
        for replicas in (2, 1):
            settings = dataclasses.replace(base, replicas=replicas, average=0.5, spin_up=0.5)
            group = _depth_batch(package)(cell, settings, (cfg["geometry"]["slope"],),
                                          slope=cfg["geometry"]["slope"],
                                          guards=importlib.import_module(
                                              f"{name}.driver").Guards(), smooth=True)
            values = {"elevation": float(cell.reference.elevation),
                      "spacing": float(cell.reference.spacing),
                      settings_module.WALL_CONTROL: settings_module.log_roughness(
                          float(cell.case.params.wall_roughness))}

            # the older DepthBatch.measure (calibration/calibrator.py) took the warm start's list
            list_arg = (None,) if "nbrs" in inspect.signature(group.measure).parameters else ()

            def run(group=group, values=values, cell=cell, list_arg=list_arg):
                flow, _ = group.measure(values, group.fresh(cell.case.state, 0),
                                        cell.reference, *list_arg, 0.5)
                flows = getattr(flow, "flows", (flow,))
                return [float(f.manning_n) for f in flows]

            run()   # compiles
            programs.append(dict(tree=name, replicas=replicas, run=run, seconds=[], n=None))
    for r in range(rounds):
        for program in programs if r % 2 == 0 else programs[::-1]:
            started = time.perf_counter()
            program["n"] = program["run"]()
            program["seconds"].append(time.perf_counter() - started)
    for program in programs:
        tree = trees[names.index(program["tree"])]
        print(json.dumps(dict(tree=tree, replicas=program["replicas"], rounds=rounds,
                              cpu_threads=os.environ.get("SPHKS_CPU_THREADS", "all"),
                              seconds_median=statistics.median(program["seconds"]),
                              seconds_all=program["seconds"], replica_n=program["n"])))


def main(argv):
    if "--calibration" in argv:
        rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 5
        calibration_measure([a for a in argv if not a.startswith("--") and not a.isdigit()][:2],
                            rounds)
        return
    if "--same-process" in argv:
        os.environ.setdefault("SPHKS_CPU_THREADS", "1")
        rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 9
        same_process([a for a in argv if not a.startswith("--") and not a.isdigit()][:2], rounds)
        return
    if argv and argv[0] == "--measure":
        print(json.dumps(measure()))
        return
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 3
    trees = [a for a in argv if not a.startswith("--") and not a.isdigit()][:2]
    env = dict(os.environ)
    env.setdefault("SPHKS_CPU_THREADS", "1")
    results = {tree: [] for tree in trees}
    for r in range(rounds):
        for tree in trees if r % 2 == 0 else trees[::-1]:
            out = subprocess.run([sys.executable, __file__, "--measure"], capture_output=True,
                                 text=True, env=dict(env, PYTHONPATH=os.path.abspath(tree)))
            if out.returncode != 0:
                raise SystemExit(out.stderr[-3000:])
            row = json.loads(out.stdout.strip().splitlines()[-1])
            results[tree].append(row)
            print(json.dumps(dict(round=r, tree=tree, **row)), flush=True)
    for tree, rows in results.items():
        print(json.dumps(dict(tree=tree, cpu_threads=env["SPHKS_CPU_THREADS"], rounds=len(rows),
                              step_ms_median=statistics.median(x["step_ms"] for x in rows),
                              gradient_s_median=statistics.median(x["gradient_s"] for x in rows))))


if __name__ == "__main__":
    main(sys.argv[1:])
