# Robustness campaign (issue 15): the three shipped scenarios over 50 random worlds, each with its own seed.
#
#   python -m sim campaign sim/campaigns/robustness.yaml --out out/robustness --workers 2
#
# What varies today: what the simulator's scenario schema has outside the vehicle — the water current, the
# environmental disturbances τ_E (seed §4.15: wave amplitudes, drift) and the sensor noise (IMU gyro bias walk,
# DVL noise, depth offset). The plant parameters of issue 15 (damping, added mass and inertia ±30 %, buoyancy
# ±2 %, centre of buoyancy ±5 mm, thruster lag 0.05–0.2 s, PWM path with dead band, DVL latency 0–100 ms) enter
# as `plant.*` keys of these parameters once the scenario's `plant:` section exists in sim/ (the scenario loader
# refuses keys it does not know, so this file cannot claim them before).
name: robustness
description: >
  simulation1, prequalification and station_keeping x 50 random worlds (water current, disturbances, sensor
  noise), one seed each. Acceptance per scenario: p95 final position error <= 5 cm, p95 final attitude error
  <= 2 deg, p95 rms position error <= 10 cm, no thrust-bound violation, no failed or non-finite run.
vehicle: auv8
scenarios: [simulation1, prequalification, station_keeping]
seeds: {count: 1, start: 1, per_variant: true}
variants:
  random:
    count: 50
    seed: 15
    parameters:
      current: {uniform: [[-0.1, -0.1, 0.0], [0.1, 0.1, 0.0]]}      # m/s NED, horizontal
      disturbances.force_amplitude: {uniform: [0.5, 2.0]}          # N (default 1)
      disturbances.moment_amplitude: {uniform: [0.05, 0.2]}        # N·m (default 0.1)
      disturbances.drift_std: {uniform: [0.5, 2.0]}                # N (default 1)
      noise.gyro_bias_walk: {uniform: [0.5e-4, 2.0e-4]}            # rad/s/√s (default 1e-4)
      noise.dvl_std: {uniform: [0.003, 0.01]}                      # m/s (default 0.005)
      noise.depth_bias_std: {uniform: [0.0, 0.01]}                 # m (default 0.002)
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
