"""The roughness atlas (``sphks atlas``): n, flow state and uniformity over a grid of row
layouts, slopes and depths, every point from several starts and replicas, run as batches.

``grid`` (points, members, batches, the grid's checks), ``run`` (one depth's cell and a
batch's members' records), ``verdict`` (one flow / two flows / no uniform flow), ``points``
(each point's row), ``report`` and ``charts`` (CSV, markdown, figures), ``job`` (what the
command does: ``job_from_config``, ``run``). The lookup that reads a finished atlas is
``analysis.atlas_map`` (below the calibration, which starts from it).
"""

from .grid import AtlasMember, Point, batches_of, check_grid, members_of, points_of
from .job import AtlasDone, AtlasJob, Progress, job_from_config, outputs_of, run
from .verdict import NONE, ONE, STATES, TWO, FlowState, MemberFlow, flow_state

__all__ = ["AtlasMember", "Point", "batches_of", "check_grid", "members_of", "points_of",
           "AtlasDone", "AtlasJob", "Progress", "job_from_config", "outputs_of", "run",
           "NONE", "ONE", "STATES", "TWO", "FlowState", "MemberFlow", "flow_state"]
