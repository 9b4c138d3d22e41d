"""Import jax-md as a lazy package: its submodules load when first used.

``import jax_md`` runs the package's ``__init__``, which imports every submodule: the
neural-network potentials (flax, e3nn-jax, scipy.signal) and ``rigid_body``, whose module
level builds shapes with eager jax operations. On a 2-core CPU that is 6-9 s of every
process, longer than a short simulation. sphks uses ``partition``, ``space``,
``dataclasses`` and ``util``, which import only each other (and jax, numpy, absl, jraph).

``install()`` puts a package object for ``jax_md`` into ``sys.modules`` that has the real
package's ``__path__`` and spec but not its eager imports; its module ``__getattr__``
(PEP 562) imports any submodule the first time it is asked for, so ``jax_md.energy`` or
``from jax_md import simulate`` in user code keep working, and every submodule is the
installed jax-md's own file. If jax-md was already imported, nothing changes.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types


def install() -> None:
    if "jax_md" in sys.modules:
        return
    spec = importlib.util.find_spec("jax_md")
    if spec is None or not spec.submodule_search_locations:
        return  # not installed: the import itself will say so
    package = types.ModuleType("jax_md", "jax-md, its submodules imported on first use")
    package.__spec__ = spec
    package.__file__ = spec.origin
    package.__path__ = list(spec.submodule_search_locations)
    package.__package__ = "jax_md"

    def __getattr__(name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        try:
            return importlib.import_module(f"jax_md.{name}")
        except ModuleNotFoundError as err:
            raise AttributeError(f"module 'jax_md' has no attribute {name!r}") from err

    package.__getattr__ = __getattr__
    sys.modules["jax_md"] = package
