# AUV8 as the seed report modelled it in 2021 (§5, §6): the constants of SONIA's control_library
# src/config/ConfigAUV8.m of that time (the seed's MATLAB model), everything else from auv8.yaml.
# For the seed's linear study only: `python -m proc_control analyze --vehicle auv8_2021 --at floating`
# reproduces §6 (floating equilibrium z = 0.2243 m, φ = -0.02362, θ = -0.00787 rad; A; B; the poles).
# Not a vehicle to fly: no added mass was estimated (§5.3), damping was guessed from AUV7 (§5.4), and the vertical
# thrusters follow the seed's sign (below), not the wiring SONIA flies since (auv8.yaml).
base: auv8
name: auv8_2021
physics:
  mass: 33.95           # kg (the report weighed 33 kg, §5.1; the MATLAB model used 33.95)
  volume: 0.037         # m³
  sub_height: 0.3       # m
  # SolidWorks tensor as the MATLAB file wrote it, with Ixy 0.001 / Iyx 0.002 unequal: symmetrised to 0.0015
  # (the model needs a symmetric M; B changes by < 0.1 %)
  I: '1.5, 0.0015, 0.01, 0.0015, 1.8, 0.005, 0.01, 0.005, 1.45'
  rg: '0.001, -0.003, 0.027'
  rb: '0.0, 0.0, -0.1'
  cdl: '45, 60, 70, 10, 7, 15'
  cdq: '1.17, 0.82, 0.756, 0.167, 0.1, 0.102'
  added_mass: '0, 0, 0, 0, 0, 0'
  # Same positions as auv8.yaml. T5–T8 turned by 180° about y relative to auv8.yaml: the seed's B (§6.2) was built
  # from its symbolic thruster matrix (control_library ThrusterMatrix.m, January 2021), where a positive thrust of
  # T5/T7 pushes the hull down (+z, NED) and T6/T8 up. SONIA's later ThrusterVector.m applied to the same rows
  # (and auv8.yaml) gives the opposite: T5/T7 up, T6/T8 down. Same frame (body NED), same reaction rule
  # F = -R(q)·[0 0 1]ᵀ; only the sign of the vertical thrusters differs.
  thrusters:
    T1: ' 0.292,  0.173, 0.082, -45, -90, 0'
    T2: '-0.292,  0.173, 0.082,  45, -90, 0'
    T3: '-0.292, -0.173, 0.082, -45, -90, 0'
    T4: ' 0.292, -0.173, 0.082,  45, -90, 0'
    T5: ' 0.181,  0.159, 0.082,   0, 180, 0'
    T6: '-0.181,  0.159, 0.082,   0,   0, 0'
    T7: '-0.181, -0.159, 0.082,   0, 180, 0'
    T8: ' 0.181, -0.159, 0.082,   0,   0, 0'
