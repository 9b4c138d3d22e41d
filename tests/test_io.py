"""``sphks.io``: pytree round trips through HDF5 and the atomic ``RunWriter``."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphks.case import Model
from sphks.geometry import PhysicsOptions, periodic_box
from sphks.io import RunWriter, load_pytree, save_pytree


@pytest.fixture(scope="module")
def case():
    # sphks.periodic_box etc., imported from their modules so that the tests also run where
    # ``sphks`` resolves as a namespace package (a stale editable install).
    return periodic_box(dimension=2, side=0.05, spacing=0.01, model=Model(),
                        options=PhysicsOptions())


@pytest.fixture(scope="module")
def trees(case):
    """The case's State (with non-trivial time, step and accelerations) and Params."""
    state = case.state
    state = state.set(
        time=jnp.asarray(0.125, dtype=state.time.dtype),
        step=jnp.asarray(7, dtype=state.step.dtype),
        acceleration=jnp.arange(state.acceleration.size, dtype=state.acceleration.dtype)
        .reshape(state.acceleration.shape),
    )
    return {"state": state, "params": case.params}


def _zeros_like(tree):
    return jax.tree_util.tree_map(jnp.zeros_like, tree)


@pytest.mark.parametrize("name", ["state", "params"])
def test_pytree_round_trip(tmp_path, trees, name):
    tree = trees[name]
    path = tmp_path / "tree.h5"
    with h5py.File(path, "w") as f:
        save_pytree(f.create_group(name), tree)
    # Load into a template of zeros: every value must come from the file, not the template.
    template = _zeros_like(tree)
    with h5py.File(path, "r") as f:
        loaded = load_pytree(f[name], template)

    assert type(loaded) is type(tree)
    flat, treedef = jax.tree_util.tree_flatten_with_path(tree)
    flat_loaded, treedef_loaded = jax.tree_util.tree_flatten_with_path(loaded)
    assert treedef_loaded == treedef
    assert len(flat) == len(flat_loaded) > 5
    for (key, original), (key_loaded, value) in zip(flat, flat_loaded):
        label = jax.tree_util.keystr(key)
        assert key_loaded == key, label
        assert isinstance(value, jax.Array), label
        assert value.dtype == original.dtype, label
        assert value.shape == original.shape, label
        np.testing.assert_array_equal(np.asarray(value), np.asarray(original), err_msg=label)


def test_round_trip_is_not_trivial(trees):
    # Guards the round-trip test: the template really differs from the data.
    state = trees["state"]
    assert float(state.time) == 0.125 and int(state.step) == 7
    assert np.any(np.asarray(state.velocity) != 0)
    assert np.any(np.asarray(trees["params"].dt) != 0)


def test_saved_datasets_are_named_by_path(tmp_path, trees):
    path = tmp_path / "tree.h5"
    with h5py.File(path, "w") as f:
        save_pytree(f.create_group("params"), trees["params"])
        assert f["params/dt"][()] == np.asarray(trees["params"].dt)
        assert f["params/boundary/position"].shape == (0, 2)
        assert f["params/gravity"].dtype == np.float32


def test_load_pytree_missing_leaf(tmp_path, trees):
    path = tmp_path / "tree.h5"
    with h5py.File(path, "w") as f:
        save_pytree(f.create_group("state"), trees["state"])
        del f["state/velocity"]
    with h5py.File(path, "r") as f, pytest.raises(KeyError, match="velocity"):
        load_pytree(f["state"], trees["state"])


class Boom(RuntimeError):
    pass


def test_run_writer_failure_leaves_no_file(tmp_path, case):
    path = tmp_path / "run.h5"
    partial = tmp_path / "run.h5.partial"
    with pytest.raises(Boom):
        with RunWriter(str(path), case, "x = 1") as writer:
            writer.snapshot(case.state, case.params)
            # While the run is in progress only the partial file exists.
            assert partial.exists()
            assert not path.exists()
            raise Boom("simulated failure")
    assert not path.exists()
    assert not partial.exists()
    assert list(tmp_path.iterdir()) == []


def test_run_writer_success_leaves_complete_file(tmp_path, case):
    path = tmp_path / "new" / "dir" / "run.h5"  # missing directories are created
    with RunWriter(str(path), case, "x = 1") as writer:
        writer.snapshot(case.state, case.params)
        writer.final(case.state, case.params)
        assert not path.exists()
    assert path.exists()
    assert not os.path.exists(str(path) + ".partial")
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.h5"]
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "sphks-run"
        assert f.attrs["config"] == "x = 1"
        assert set(json.loads(f.attrs["provenance"])) == {"commit", "command", "written"}
        assert int(f.attrs["n_fluid"]) == case.n_fluid == 25
        assert f["snapshots/position"].shape == (1, 25, 2)
        np.testing.assert_array_equal(f["snapshots/position"][0], np.asarray(case.state.position))
        loaded = load_pytree(f["state"], _zeros_like(case.state))
    np.testing.assert_array_equal(np.asarray(loaded.velocity), np.asarray(case.state.velocity))


def test_an_experiments_json_records_what_produced_it(tmp_path, monkeypatch):
    """experiments/_tables.write_json: the result and, under "provenance", ``origin()``."""
    monkeypatch.syspath_prepend(str(Path(__file__).parent.parent / "experiments"))
    monkeypatch.setattr(sys, "argv", ["experiments/gradient_check.py", "--windows", "8"])
    from _tables import write_json

    path = tmp_path / "result.json"
    write_json(str(path), {"manning_n": 0.0201}, indent=1)
    data = json.loads(path.read_text())
    assert data["manning_n"] == 0.0201
    assert set(data["provenance"]) == {"commit", "command", "written"}
    assert data["provenance"]["command"] == "gradient_check.py --windows 8"



def test_csv_headers_carry_units_and_read_back_bare(tmp_path):
    """A table's CSV header: each number's unit in brackets ("-" dimensionless), words
    without; an interval column has its quantity's unit; ``read_csv`` gives the bare names;
    the experiments' tables (experiments/_tables.py) head theirs the same way."""
    import sys

    from sphks.io.table import bare, headed, read_csv, unit_of, write_csv

    assert headed("manning_n") == "manning_n [s/m^(1/3)]"
    assert headed("froude") == "froude [-]" and headed("profile_shape") == "profile_shape"
    assert unit_of("ks_fit_blocks_low") == "m" and unit_of("steady") is None
    assert bare("manning_n [s/m^(1/3)]") == "manning_n" and bare("regime") == "regime"
    path = tmp_path / "t.csv"
    write_csv(str(path), ("bulk_velocity", "regime"), [{"bulk_velocity": 0.5,
                                                         "regime": "subcritical"}])
    assert path.read_text().splitlines()[0] == "bulk_velocity [m/s],regime"
    assert read_csv(str(path)) == [{"bulk_velocity": "0.5", "regime": "subcritical"}]
    sys.path.insert(0, str(Path(__file__).parent.parent / "experiments"))
    try:
        import _tables
    finally:
        sys.path.pop(0)
    _tables.write_tables([{"run": "a", "manning_n": 0.03, "wall_roughness_mm": 1.0}],
                         ("run", "manning_n", "wall_roughness_mm"), str(tmp_path / "e"))
    assert (tmp_path / "e.csv").read_text().splitlines()[0] == (
        "run,manning_n [s/m^(1/3)],wall_roughness_mm [mm]")


def test_a_process_records_the_commit_it_started_with(monkeypatch):
    """``origin()``'s commit is asked of git once per process: a long job's later files
    name the code it runs, not a commit made in the checkout while it ran."""
    from sphks.io import provenance

    provenance.code_commit.cache_clear()
    calls = []

    def fake_run(args, **kw):
        calls.append(args)
        import subprocess
        return subprocess.CompletedProcess(args, 0, stdout=f"abc{len(calls)}\n", stderr="")

    monkeypatch.setattr(provenance.subprocess, "run", fake_run)
    first = provenance.origin(["sphks"])["commit"]
    assert provenance.origin(["sphks"])["commit"] == first
    assert len(calls) == 2   # rev-parse and status, once
    provenance.code_commit.cache_clear()
