"""sphks imports only the jax-md submodules it uses; the rest still load on demand."""

import json
import subprocess
import sys

CODE = """
import json, sys
import sphks, jax_md
loaded = sorted(m for m in sys.modules if m.startswith("jax_md."))
from jax_md import energy          # a submodule sphks never uses
import jax_md.simulate
print(json.dumps(dict(loaded=loaded, energy=energy.__file__, simulate=jax_md.simulate.__name__,
                      partition=jax_md.partition.__file__, lj=callable(energy.lennard_jones))))
"""


def test_import_sphks_loads_only_the_jax_md_parts_it_uses():
    proc = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "jax_md.rigid_body" not in out["loaded"] and "jax_md.nn" not in out["loaded"]
    assert "jax_md.partition" in out["loaded"]
    # the on-demand submodules are the installed package's own files
    assert out["energy"].endswith("jax_md/energy.py")
    assert out["partition"].endswith("jax_md/partition.py")
    assert out["simulate"] == "jax_md.simulate" and out["lj"]
