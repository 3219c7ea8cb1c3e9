"""The obstacle side of the diagram (paper Secs. III and V): depth sectors -> local
particle map (eq. 14) -> repulsive avoidance velocity ^H v_o, added to the operator's
desired velocity (eq. 7).

    depth_image --> ObstacleSectors --points--> ObstacleMap --obstacle_points--+--> ObstacleAvoidance --> v_o
    phi_theta_hat -----^       |         v_hat, psi_dot_hat --^                 |        v_d --^
                               +--points--> FloorBelow --floor_point------------+

The floor below (``systems/floor_below.py``, on unless ``obstacles.floor_below`` is null) is one
more obstacle point after the map's per-cell points. The free-space evidence
(``systems/free_space.py``, from the same depth frames) tells the avoidance how far
each horizontal direction is known to be free: "no data, no go" (unless
``obstacles.no_data_go``).

The sum v_r = v_d + v_o of eq. 7 is a Drake ``Adder`` here, so that the avoidance sees
the operator's v_d itself (it limits the approach speed along each obstacle direction).
"""

from dataclasses import dataclass

from pydrake.systems.framework import OutputPort
from pydrake.systems.primitives import Adder, Multiplexer

from systems.camera_view import CameraView
from systems.floor_below import FloorBelow
from systems.frame_pipeline import ProcessingLatencyParams
from systems.free_space import FreeSpaceMap
from systems.obstacle_avoidance import ObstacleAvoidance
from systems.obstacle_map import PARTICLE_FIELDS, ObstacleMap
from systems.obstacle_sectors import POINT_FIELDS, ObstacleSectors
from uavdiagram.camera import CameraFrames
from uavdiagram.config import ObstaclesConfig
from uavdiagram.wiring import Wiring


@dataclass
class ObstaclePipeline:
    """What :func:`add_obstacle_avoidance` made: the tracker's reference and the blocks
    other parts of the diagram read."""

    v_r: OutputPort
    """v_r = v_d + v_o (eq. 7)."""
    local_map: ObstacleMap
    floor_below: FloorBelow | None


def add_obstacle_avoidance(w: Wiring, settings: ObstaclesConfig, camera: CameraFrames, tick_s: float,
                           vehicle, attitude, v_hat: OutputPort, v_d: OutputPort,
                           latency: ProcessingLatencyParams | None = None) -> ObstaclePipeline:
    """Wires sectors, map and avoidance on the camera's depth frames (each frame read one
    IMU period ``tick_s`` after it is taken; the map and the free space update at their
    own ``update_period_s``; with ``latency`` the sectors' results reach the map after
    it, ``systems/frame_pipeline.py``); v_r = v_d + v_o (eq. 7). The onboard camera
    calibration maps the depths into H."""
    builder, log = w.builder, w.output
    depth_image, K, width, height = camera.depth_image, camera.K, camera.width, camera.height
    period, tick = camera.period_s, tick_s
    R_QC, p_QC = vehicle.onboard_R_QC, vehicle.onboard_p_QC
    sectors = w.add("obstacle_sectors", ObstacleSectors(
        settings.sectors, K, width, height, period, tick, R_QC, p_QC, latency))
    n_points = settings.sectors.n_sectors * settings.sectors.m_sectors
    view = CameraView(K, width, height, R_QC, p_QC)
    local_map = w.add("obstacle_map", ObstacleMap(settings.map, n_points, period, 2 * tick, view,
                                                  delayed_frames=latency is not None))
    if latency is not None:
        builder.Connect(sectors.GetOutputPort("frame_time"), local_map.GetInputPort("frame_time"))
    rows = local_map.n_cells + (1 if settings.floor_below is not None else 0)
    n_free_bins = 0 if settings.no_data_go else settings.free_space.n_bins
    avoidance = w.add("obstacle_avoidance", ObstacleAvoidance(rows, settings.avoidance, n_free_bins))
    if n_free_bins:
        free = w.add("free_space", FreeSpaceMap(settings.free_space, K, width, height,
                                                R_QC, p_QC, period, tick))
        builder.Connect(depth_image, free.GetInputPort("depth_image"))
        builder.Connect(attitude.GetOutputPort("phi_theta"), free.GetInputPort("phi_theta_hat"))
        builder.Connect(v_hat, free.GetInputPort("v_hat"))
        builder.Connect(attitude.GetOutputPort("psi_dot_hat"), free.GetInputPort("psi_dot_hat"))
        builder.Connect(free.GetOutputPort("free_distance"), avoidance.GetInputPort("free_distance"))
        w.log("free_distance", free.GetOutputPort("free_distance"),
              [f"bin_{b}" for b in range(n_free_bins)], "m (H)", period=log.map_log_period_s)
        w.log("no_data_limited", avoidance.GetOutputPort("no_data_limited"), ["limited"], "1")
    builder.Connect(depth_image, sectors.GetInputPort("depth_image"))
    builder.Connect(attitude.GetOutputPort("phi_theta"), sectors.GetInputPort("phi_theta_hat"))
    builder.Connect(sectors.GetOutputPort("points"), local_map.GetInputPort("points"))
    builder.Connect(sectors.GetOutputPort("frame_attitude"), local_map.GetInputPort("frame_attitude"))
    builder.Connect(v_hat, local_map.GetInputPort("v_hat"))
    builder.Connect(attitude.GetOutputPort("psi_dot_hat"), local_map.GetInputPort("psi_dot_hat"))
    obstacle_points = local_map.GetOutputPort("obstacle_points")
    floor = None
    if settings.floor_below is not None:
        floor = w.add("floor_below", FloorBelow(settings.floor_below, n_points, settings.sectors.n_sectors))
        builder.Connect(sectors.GetOutputPort("points"), floor.GetInputPort("points"))
        both = w.add("map_and_floor_points", Multiplexer([obstacle_points.size(), len(POINT_FIELDS)]))
        builder.Connect(obstacle_points, both.get_input_port(0))
        builder.Connect(floor.GetOutputPort("floor_point"), both.get_input_port(1))
        obstacle_points = both.get_output_port()
    builder.Connect(obstacle_points, avoidance.GetInputPort("obstacle_points"))
    builder.Connect(v_d, avoidance.GetInputPort("v_d"))
    v_r = w.add("v_d_plus_v_o", Adder(2, 3))
    builder.Connect(v_d, v_r.get_input_port(0))
    builder.Connect(avoidance.GetOutputPort("v_o"), v_r.get_input_port(1))
    w.log("v_o", avoidance.GetOutputPort("v_o"), ["v_o_x", "v_o_y", "v_o_z"], "m/s (H)")
    w.log("map_closest", local_map.GetOutputPort("closest"), ["x", "y", "z", "distance"], "m (H)",
          period=log.proximity_period_s)
    w.log("estimated_distance", avoidance.GetOutputPort("closest_distance"), ["distance"], "m",
          period=log.proximity_period_s)
    w.log("map_coverage", local_map.GetOutputPort("azimuth_coverage_deg"), ["coverage"], "deg",
          period=log.proximity_period_s)
    w.log("map_cells", local_map.GetOutputPort("cell_nearest"),
          [f"{cell}_{name}" for cell in range(local_map.n_cells) for name in PARTICLE_FIELDS],
          "m, s (H)", period=log.map_log_period_s)
    w.log("missing_depth_frames", sectors.GetOutputPort("missing_frames"), ["count"], "1",
          period=log.proximity_period_s)
    w.log("map_particles", local_map.GetOutputPort("n_particles"), ["count"], "1",
          period=log.proximity_period_s)
    return ObstaclePipeline(v_r.get_output_port(), local_map, floor)
