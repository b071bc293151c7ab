# Robustness campaign (issue 15): the three shipped scenarios, each against 50 random plants that are not the
# controller's model (the controller keeps the vehicle file; docs/plant.md), one seed per plant.
#
#   python -m sim campaign sim/campaigns/robustness.yaml --out out/robustness --workers 2
#
# Every plant: damping (linear and quadratic), added mass and inertia each scaled in [0.7, 1.3]; buoyancy ±2 %
# (displaced volume scaled in [0.98, 1.02]); centre of buoyancy moved by up to ±5 mm on each axis; thrusters
# through the real path (node's PWM in whole µs -> T-200 table with its dead band) with a first-order lag of
# 0.05–0.2 s; DVL latency 0–100 ms. The scenarios' own disturbances, current and sensor noise stay as shipped.
name: robustness
description: >
  simulation1, prequalification and station_keeping x 50 random plants (damping, added mass, inertia +-30 %,
  buoyancy +-2 %, centre of buoyancy +-5 mm, PWM path with dead band, thruster lag 0.05-0.2 s, DVL latency
  0-100 ms), one seed each. Acceptance per scenario: p95 final position error <= 5 cm, p95 final attitude error
  <= 2 deg, p95 rms position error <= 10 cm, no thrust-bound violation, no failed or non-finite run.
vehicle: auv8
scenarios: [simulation1, prequalification, station_keeping]
seeds: {count: 1, start: 1, per_variant: true}
set:
  plant.thrusters.pwm: true          # thrust -> PWM (whole µs) -> T-200 table at the battery voltage, dead band on
variants:
  random:
    count: 50
    seed: 15
    parameters:
      plant.physics.cdl.scale: {uniform: [0.7, 1.3]}
      plant.physics.cdq.scale: {uniform: [0.7, 1.3]}
      plant.physics.added_mass.scale: {uniform: [0.7, 1.3]}
      plant.physics.inertia.scale: {uniform: [0.7, 1.3]}
      plant.physics.volume.scale: {uniform: [0.98, 1.02]}
      plant.physics.rb.offset: {uniform: [[-0.005, -0.005, -0.005], [0.005, 0.005, 0.005]]}   # m
      plant.thrusters.lag_s: {uniform: [0.05, 0.2]}                                          # s
      plant.sensors.dvl.latency: {uniform: [0.0, 0.1]}                                       # s
acceptance:
  final_position_error_m: {p95: 0.05}
  final_attitude_error_deg: {p95: 2.0}
  rms_position_error_m: {p95: 0.10}
  max_thrust_violation_n: {max: 0.0}
worst: {by: final_position_error_m, count: 5}
stats:
  - rms_position_error_m
  - final_position_error_m
  - max_position_error_m
  - rms_attitude_error_deg
  - final_attitude_error_deg
  - max_thrust_violation_n
  - final_navigation_error_m
