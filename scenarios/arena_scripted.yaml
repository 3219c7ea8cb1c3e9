# The paper's arena (Sec. VII): 10 m x 10 m, a tall column near the centre, a textured
# carpet, a desk and boxes (scenarios/models/arena.sdf). As in the paper's run the
# vehicle rests on the floor, takes off at 2 s, is driven around and lands, flying on
# its onboard estimates only (RGB-D odometry + IMU, Sec. IV). Until the
# haptic operator arrives (eqs. 1-8), the operator is a scripted velocity command in
# the horizontal frame H (NED: x forward, y right, z down; psi_dot > 0 turns right).
# Fields left out take the defaults documented in uavdiagram/config.py.
duration_s: 34.0
seed: 1
velocity_source:
  kind: odometry
vehicle:
  initial_position_m: [-4.0, -1.5, 0.0]   # feet on the floor, facing +x_W
  initial_yaw_deg: 0.0
supervisor:
  takeoff_time_s: 2.0
  takeoff_height_m: 1.0
  landing_time_s: 26.0
operator:
  kind: velocity_script
  script:
    - {t: 0.0,  v: [0.0, 0.0, 0.0], psi_dot: 0.0}
    - {t: 5.0,  v: [0.4, 0.0, 0.0], psi_dot: 0.0}    # forward, passing the column 1 m to its right
    - {t: 11.0, v: [0.0, 0.0, 0.0], psi_dot: 0.4}    # stop and turn right on the spot (~70 deg)
    - {t: 14.0, v: [0.3, 0.0, 0.0], psi_dot: 0.0}    # forward again, towards the south wall
    - {t: 19.0, v: [0.0, -0.2, -0.2], psi_dot: 0.0}  # sideways to the left while climbing
    - {t: 22.0, v: [0.0, 0.0, 0.0], psi_dot: 0.0}    # hover until the landing
