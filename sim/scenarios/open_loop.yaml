# Seed §4.15, figures 21–22: the vehicle in open loop (no controller) under the disturbances τ_E — "with a zero
# command it is no longer possible to predict the position and the orientation of the submarine" — then the response
# to a scripted step of the SpaceNav wrench. Mode 20: SONIA's open loop from SpaceNav (full stick = manual.max_force
# N / manual.max_torque N·m, allocated to the thrusters without the MPC). No waypoints: the tracking metrics are not
# applicable; drift_m, max_tilt_deg and heading_change_deg measure the response.
name: open_loop
description: seed figures 21–22 — open-loop drift under the disturbances, then surge and yaw steps
duration: 30.0            # s of simulated time
seed: 1
start:
  position: [0.0, 0.0, 1.0]       # m, NED: submerged 1 m (the plant rises towards its floating depth)
  orientation: [0.0, 0.0, 0.0]
mode: 20                  # open loop from /spacenav/twist
events: {kill_switch: 0.0, set_mode: 0.5}
disturbances: {enabled: true}
twist:                    # /spacenav/twist, each axis in [-1, 1]
  - {axis: surge, start: 15.0, duration: 5.0, step: 0.5}   # 10 N forward for 5 s
  - {axis: yaw, start: 22.0, duration: 4.0, step: 0.4}     # 2 N·m about z for 4 s
