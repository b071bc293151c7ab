# The seed report's 2021 controller (GPA791 report §7.3): thrust bounds (Tableau 5), horizons and sample time
# (Tableau 4), velocity limits (Tableau 6), the weights of Tableau 7, and the SpaceNav rule of Tableau 13.
# Overlaid on a vehicle file with --profile seed2021.
#
# What the profile changes: the controller only. Every mode the shipped scenarios and SONIA's missions use runs the
# seed's weights: the position modes (2 and 30; 10 and 11, which simulation1/2 and the other scenarios use; the
# alignment mode 40) run the `seed2021` set (Tableau 7), the SpaceNav modes (1, 19) the seed's velocity set
# (Tableau 7's weights moved to the velocities, as §7.3.3 says to do for velocity control; the c19 of SONIA's 2021
# ConfigAUV8.m). Mode 31 keeps the weights uploaded at run time (set_mpc_gains); 0, 20, 21 use no MPC. A mode added
# to the vehicle file later must be mapped here too (tests/test_seed2021.py checks that none is left out).
#
# What stays from the vehicle file (2023), and why: the physics (mass, volume, inertia, centres, damping, added mass,
# thruster geometry and sign) and the power, sensor and safety settings. The seed's own constants were provisional:
# mass 33 kg and 27 L (the vehicle sank, §5.2), no added mass (§5.3), damping guessed from AUV7 (§5.4), pandemic-time
# simulation only; auv8.yaml holds SONIA's later constants and the vertical-thruster sign the vehicle flies with.
# The seed's 2021 model itself is shipped as the vehicle auv8_2021, to reproduce its linear study (§6):
# `python -m proc_control analyze --vehicle auv8_2021`.
mpc:
  tmax: 29.0                   # N (Tableau 5)
  tmin: -24.0                  # N
  p: 4                         # prediction horizon (Tableau 4)
  m: 2                         # control horizon
  ts: 0.25                     # s
  max_linear_velocity: 1.0     # m/s (Tableau 6)
  max_angular_velocity: 0.2    # rad/s
  gains:
    default: {ov: '70,60,70,50,50,50,50,0,0,0,0,0,0', mv: '0.2,0.2,0.2,0.2,0.2,0.2,0.2,0.2', mvr: '0.1,0.1,0.1,0.1,0.3,0.3,0.3,0.3'}
    seed2021: {ov: '70,60,70,50,50,50,50,0,0,0,0,0,0', mv: '0.2,0.2,0.2,0.2,0.2,0.2,0.2,0.2', mvr: '0.1,0.1,0.1,0.1,0.3,0.3,0.3,0.3'}
    seed2021_velocity: {ov: '0,0,0,0,0,0,0,70,60,70,50,50,50', mv: '0.2,0.2,0.2,0.2,0.2,0.2,0.2,0.2', mvr: '0.1,0.1,0.1,0.1,0.3,0.3,0.3,0.3'}
modes:
  1: {behaviour: spacenav, gains: seed2021_velocity}
  2: {behaviour: trajectory, gains: seed2021}
  10: {behaviour: trajectory, gains: seed2021}
  11: {behaviour: single_waypoint, gains: seed2021}
  19: {behaviour: spacenav, gains: seed2021_velocity}
  30: {behaviour: single_waypoint, gains: seed2021}
  40: {behaviour: align, gains: seed2021}     # this stack's alignment mode (after the seed, §9.2's plan)
manual:
  spacenav: seed2021           # Tableau 13: each axis (-1..1) is the velocity itself, m/s and rad/s, no sign change
