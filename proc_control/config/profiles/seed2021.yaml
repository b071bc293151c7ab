# The seed report's 2021 controller profile (GPA791 report §5 and §7): thrust bounds, horizons, sample time, weights.
# Overlaid on a vehicle file with --profile seed2021; physics stay the vehicle's.
mpc:
  tmax: 29.0
  tmin: -24.0
  p: 4
  m: 2
  ts: 0.25
  max_linear_velocity: 1.0
  max_angular_velocity: 0.2
  gains:
    default: {ov: '70,60,70,50,50,50,50,0,0,0,0,0,0', mv: '0.2,0.2,0.2,0.2,0.2,0.2,0.2,0.2', mvr: '0.1,0.1,0.1,0.1,0.3,0.3,0.3,0.3'}
