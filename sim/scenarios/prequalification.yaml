# Seed §10.2 (Simulation 2, figures 60–66) and RoboSub's pre-qualification: start 1 m deep, pass a 3 m wide gate
# 10 m ahead, go around a pole 10 m beyond the gate — descending on the approach, then rising while turning
# (depth and heading change together, as the seed's trajectory), clockwise seen from above — and come back
# through the gate. Absolute waypoints (AddPose frame 0), SONIA's mode 10.
name: prequalification
description: seed §10.2 / RoboSub pre-qualification — through the gate, around the pole, back through the gate
duration: 125.0
seed: 1
start:
  position: [0.0, 0.0, 1.0]
  orientation: [0.0, 0.0, 0.0]
mode: 10
interpolation_method: 0
waypoints:
  - {position: [10.0, 0.0, 1.0], orientation: [0.0, 0.0, 0.0]}      # through the gate
  - {position: [18.0, -2.0, 2.0], orientation: [0.0, 0.0, 0.0]}     # approach west of the pole, 1 m deeper
  - {position: [20.0, -2.0, 2.0], orientation: [0.0, 0.0, 0.0]}
  - {position: [22.0, 0.0, 1.5], orientation: [0.0, 0.0, 90.0]}     # beyond the pole: rising and turning
  - {position: [20.0, 2.0, 1.0], orientation: [0.0, 0.0, 180.0]}
  - {position: [18.0, 0.0, 1.0], orientation: [0.0, 0.0, 180.0]}
  - {position: [10.0, 0.0, 1.0], orientation: [0.0, 0.0, 180.0]}    # back through the gate
  - {position: [5.0, 0.0, 1.0], orientation: [0.0, 0.0, 180.0]}
events: {kill_switch: 0.0, set_mode: 0.5, waypoints: 1.0}
rates: {plant: 100.0, imu: 100.0, dvl: 20.0, depth: 20.0, truth: 50.0}
disturbances: {enabled: true}
current: [0.0, 0.0, 0.0]
noise:                    # sim.noise defaults (VN-100, PathFinder, ISD4000 orders of magnitude), but:
  enabled: true
  dvl_bias_std: 0.0       # the DVL bias is taken as calibrated out: dead reckoning integrates it into a drift
                          # (1 mm/s -> 6 cm/min) no controller can see; final_navigation_error_m reports the drift
gate:
  position: [10.0, 0.0, 1.0]      # m, NED centre of the opening; the gate is the plane x = 10 m
  width: 3.0                      # m
pole:
  position: [20.0, 0.0]           # m, NED
acceptance:               # issue #4
  rms_position_error_m: 0.15
  gate_passed_both_ways: true
