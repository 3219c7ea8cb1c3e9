# The arena (Sec. VII) flown through the haptic device: the operator's hand pushes the
# omega.6 handle forward (eq. 2: the UAV moves along alpha, the camera direction),
# turns with a sideways push (eq. 3) and releases; pan-scanning (eqs. 4-6) swings the
# yaw while the UAV keeps flying straight; the operator feels the lag (eqs. 15-18).
# Onboard estimates only (RGB-D odometry + IMU, Sec. IV).
duration_s: 40.0
seed: 2
vehicle:
  initial_position_m: [-4.0, 1.5, 0.0]
  initial_yaw_deg: -45.0          # nose 45 deg left of +x_W: the camera looks along +x_W
velocity_source:
  kind: odometry
supervisor:
  takeoff_time_s: 2.0
  landing_time_s: 34.0
operator:
  kind: haptic
  hand_script:                    # intended handle positions q in D (NED) [m]
    - {t: 0.0,  q: [0.0, 0.0, 0.0]}
    - {t: 6.0,  q: [0.0, 0.0, 0.0]}
    - {t: 7.0,  q: [0.03, 0.0, 0.0]}     # forward: ~0.35 m/s along alpha
    - {t: 14.0, q: [0.03, 0.0, 0.0]}
    - {t: 15.0, q: [0.0, -0.02, 0.0]}    # sideways (eq. 3: handle left -> turn right)
    - {t: 17.0, q: [0.0, -0.02, 0.0]}
    - {t: 18.0, q: [0.0, 0.0, 0.0], mode: release}
reference:
  generator:
    pan_scanning: true
    A: 0.5                        # rad/s (the original implementation's value)
    omega: 1.0                    # rad/s
  pan_factors: auto               # A'_omega, phi_omega from the linearised yaw loop
