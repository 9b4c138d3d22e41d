"""Pytrees (``State``, ``Params``, neighbour lists) as HDF5 groups, one dataset per leaf."""

from __future__ import annotations

import dataclasses

import h5py
import jax
import numpy as np


def _leaves_with_names(tree):
    flat, treedef = jax.tree_util.tree_flatten_with_path(tree)
    names = ["/".join(_key_name(k) for k in path) for path, _ in flat]
    return names, [leaf for _, leaf in flat], treedef


def _key_name(key) -> str:
    for attr in ("name", "key", "idx"):
        if hasattr(key, attr):
            return str(getattr(key, attr))
    return str(key)


def save_pytree(group: h5py.Group, tree) -> None:
    """Write every leaf of ``tree`` as a dataset named by its path."""
    names, leaves, _ = _leaves_with_names(tree)
    for name, leaf in zip(names, leaves):
        group.create_dataset(name, data=np.asarray(leaf))


def load_pytree(group: h5py.Group, template, absent_ok=()):
    """A pytree shaped like ``template`` with the leaves stored in ``group``; a leaf named in
    ``absent_ok`` that ``group`` lacks keeps the template's value."""
    names, leaves, treedef = _leaves_with_names(template)
    loaded = []
    for name, leaf in zip(names, leaves):
        if name not in group and name in absent_ok:
            loaded.append(jax.numpy.asarray(leaf))
            continue
        if name not in group:
            raise KeyError(f"{group.name}/{name} missing from {group.file.filename}")
        data = group[name][()]
        expected = np.shape(leaf)
        if np.shape(data) != expected:
            raise KeyError(f"{group.name}/{name} has shape {np.shape(data)}, expected "
                           f"{expected} (from another case)")
        loaded.append(jax.numpy.asarray(data, dtype=np.asarray(leaf).dtype))
    return jax.tree_util.tree_unflatten(treedef, loaded)


def save_neighbors(group: h5py.Group, nbrs) -> None:
    """The parts of a jax-md neighbour list that a restart needs to continue bitwise."""
    group["idx"] = np.asarray(nbrs.idx)
    group["reference_position"] = np.asarray(nbrs.reference_position)
    group.attrs["max_occupancy"] = nbrs.max_occupancy
    group.attrs["cell_list_capacity"] = (-1 if nbrs.cell_list_capacity is None
                                         else int(nbrs.cell_list_capacity))


def load_neighbors(group: h5py.Group, allocated):
    """``allocated`` (a list freshly allocated for the restored state) with the stored
    indices, reference positions and capacities."""
    capacity = int(group.attrs["cell_list_capacity"])
    return dataclasses.replace(
        allocated, idx=jax.numpy.asarray(group["idx"][()]),
        reference_position=jax.numpy.asarray(group["reference_position"][()]),
        max_occupancy=int(group.attrs["max_occupancy"]),
        cell_list_capacity=None if capacity < 0 else capacity)
