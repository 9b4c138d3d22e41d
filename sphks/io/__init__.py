"""Files: one module per format, one atomic-write helper.

- ``atomic``: every file is written as ``PATH.partial`` and renamed when complete
- ``paths``: derived file names (``STEM.ckpt.h5``, ...) and the checks made on every
  output location before any work
- ``checks``: the checks made on every file a command reads (``BadFile``)
- ``pytree``: State / Params / neighbour lists as HDF5 groups
- ``run_file``: the run file of ``sphks run``; ``checkpoint``: its restart checkpoint
- ``sweep_file``: the sweep file of ``sphks sweep``
- ``calibration_report``: the report file of ``sphks calibrate`` (resumable)
- ``xdmf``, ``vtk``: particle files for ParaView; ``table``: CSV tables
- ``transfer``: the transfer block (what another SPH code must reproduce to use a layout
  or a k_s) and the layout's particle file (``sphks transfer``, the calibration report)
- ``provenance``: package versions and the device, the commit and the command, for file headers
"""

from .checkpoint import CheckpointMismatch, load_checkpoint
from .checks import BadFile
from .paths import OutputError
from .provenance import origin, versions
from .pytree import load_pytree, save_pytree
from .run_file import RunWriter, read_snapshots
from .vtk import write_vtk
from .xdmf import write_xdmf

__all__ = ["BadFile", "CheckpointMismatch", "OutputError", "RunWriter", "load_checkpoint",
           "load_pytree", "origin", "read_snapshots", "save_pytree", "versions", "write_vtk",
           "write_xdmf"]
