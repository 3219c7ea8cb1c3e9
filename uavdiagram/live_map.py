"""The obstacle map in Meshcat's live view (Sec. V): the per-cell nearest particles
(``ObstacleMap``'s ``cell_nearest``) as a point cloud in the world, coloured by age
like the recording (``uavdiagram/recording.py``), published while the run goes on.

Point clouds are not part of Meshcat recordings (only transforms and properties are
animated), so the recording animates its own sphere pool from the log and
:func:`uavdiagram.recording.write_recording` deletes this live cloud first.
"""

import numpy as np

from pydrake.geometry import Meshcat, Rgba
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem

from systems.frames import R_WH, psi_from_quaternion_WB
from systems.obstacle_map import PARTICLE_FIELDS, unpack_particles

LIVE_MAP_PATH = "/live/obstacle_map"
POINT_SIZE_M = 0.05

#: age classes of the map particles: (oldest age in the class [s], colour); fresh ones red
#: like the paper's onboard view (Figs. 9-10), fading to grey as they age unseen
PARTICLE_AGE_CLASSES = ((0.5, Rgba(0.95, 0.1, 0.1, 1.0)), (2.0, Rgba(1.0, 0.55, 0.1, 1.0)),
                        (np.inf, Rgba(0.55, 0.55, 0.6, 1.0)))


def particle_age_class(age: np.ndarray) -> np.ndarray:
    """Index into ``PARTICLE_AGE_CLASSES`` of particles of the given ages [s]."""
    return np.searchsorted(np.array([limit for limit, _ in PARTICLE_AGE_CLASSES]), age)


def age_colours(age: np.ndarray) -> np.ndarray:
    """(3, N) uint8 colours of particles of the given ages [s], by the recording's classes."""
    rgb = np.array([[c.r(), c.g(), c.b()] for _, c in PARTICLE_AGE_CLASSES])
    return np.rint(255 * rgb[particle_age_class(age)]).astype(np.uint8).T


class LiveMapParticles(LeafSystem):
    """Publishes the map's particles to ``meshcat`` every ``period_s``: ^W p = ^W p_Q +
    R_H^W ^H p with H from the plant's body state (display only, never fed back).

    Inputs: ``cell_nearest`` (5 M), ``body_state`` (13: q_WB, p_WB, w, v)."""

    def __init__(self, meshcat: Meshcat, n_cells: int, period_s: float):
        super().__init__()
        self._meshcat = meshcat
        self._cells = self.DeclareVectorInputPort("cell_nearest", len(PARTICLE_FIELDS) * n_cells)
        self._body = self.DeclareVectorInputPort("body_state", 13)
        self.DeclarePeriodicPublishEvent(period_s, 0.0, self._publish)

    def _publish(self, context):
        P_H, age, valid = unpack_particles(self._cells.Eval(context))
        x = self._body.Eval(context)
        p_W = x[4:7, None] + R_WH(psi_from_quaternion_WB(x[0:4])) @ P_H[valid].T
        cloud = PointCloud(p_W.shape[1], Fields(BaseField.kXYZs | BaseField.kRGBs))
        cloud.mutable_xyzs()[:] = p_W
        cloud.mutable_rgbs()[:] = age_colours(age[valid])
        self._meshcat.SetObject(LIVE_MAP_PATH, cloud, POINT_SIZE_M)
