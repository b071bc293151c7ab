# Pool test plan for system identification (issue 16; seed §5.3–5.4): one axis excited at a time between MPC holds
# (mode 11) that bring the vehicle back to the same pose, plus rest with zero thrust (mode 0: floating still at the
# surface gives the centre of buoyancy, seed §5.4) and held depth (the steady heave thrust is the net buoyancy, the
# steady roll/pitch moments give rb x, y).
# Surge, sway, heave and yaw are excited in SONIA's mode 19: the MPC follows the twist as a velocity on one axis and
# holds the other velocities at zero. Open loop (mode 20) is used only for the short roll and pitch doublets: a
# simulated open-loop surge step of 0.6 × 20 N tipped AUV8 over by 119° (Munk moment against a 1 mm metacentric height).
# Order: what the acceptance needs (surge, sway, heave, yaw; PRBS for the added mass) comes in the first 70 %; the
# last 30 % (most of the sway PRBS, the roll and pitch doublets, the ascent and rest) is what
# `bag_tools identify` holds out by default (--holdout 0.3) to score the fit on data it did not use.
# `python -m sim plan identification` prints it as a crew follows it; `python -m sim run identification` runs it.
# Twists are SpaceNav's normalised values (/spacenav/twist, each in [-1, 1]): mode 19 follows twist × (max_linear_velocity,
# max_angular_velocity) with SONIA's sign flip on the angular axes; mode 20 applies twist × manual.max_force /
# max_torque. `trim: buoyancy` adds the heave twist that cancels the vehicle file's net buoyancy (B − W)/max_force
# (auv8: +0.50 ≈ 9.9 N down) so that an open-loop segment does not surface at once.
name: identification
description: system identification — per-DOF velocity steps and PRBS between MPC holds, rest with zero thrust
seed: 1
start:
  position: [0.0, 0.0, 0.0]
  at_surface: true
  orientation: [0.0, 0.0, 0.0]
events: {kill_switch: 0.0, set_mode: 0.5}
rates: {plant: 100.0, imu: 100.0, dvl: 20.0, depth: 20.0, truth: 50.0}
disturbances: {enabled: false}   # a pool at 1.5–2 m is calm; --set disturbances.enabled=true rehearses the seed's τ_E
current: [0.0, 0.0, 0.0]
noise: {enabled: true}
safety:                   # the crew kills the vehicle beyond these; sim run reports the run's extremes against them
  max_depth: 3.0          # m
  min_depth: 0.4          # m, in the open-loop segments
  max_speed: 0.8          # m/s
  max_rate: 0.6           # rad/s
  max_tilt_deg: 35.0      # deg, roll or pitch
segments:
  - name: rest at the surface
    mode: 0
    duration: 25.0
    note: zero thrust, floating still; the attitude at rest gives the centre of buoyancy (seed §5.4)
  - name: dive and hold
    mode: 11
    duration: 30.0
    waypoint: {position: [0.0, 0.0, 1.5], orientation: [0.0, 0.0, 0.0]}
    note: the steady thrust while holding is the net buoyancy (heave) and the rb moments (roll, pitch)
  - name: surge steps
    mode: 19
    twist: {axis: surge, levels: [0.3, -0.3, 0.0, 0.6, -0.6, 0.0], hold: 4.0}
    note: 0.3 and 0.6 m/s (two speeds separate linear from quadratic damping); the onsets give the added mass
  - name: hold
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 1.5], orientation: [0.0, 0.0, 0.0]}
  - name: surge PRBS
    mode: 19
    twist: {axis: surge, prbs: {amplitude: 0.5, bit: 0.5, order: 6}}
    note: 63 bits of ±0.5 m/s, 0.5 s each — broadband data; the fast switching is what separates the surge added mass
  - name: hold
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 1.5], orientation: [0.0, 0.0, 0.0]}
  - name: heave steps
    mode: 19
    twist: {axis: heave, levels: [0.25, -0.25, 0.0, 0.15, -0.15, 0.0], hold: 4.0}
    note: 0.25 and 0.15 m/s down and up (steady heave thrust = net buoyancy + heave damping)
  - name: hold
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 1.5], orientation: [0.0, 0.0, 0.0]}
  - name: sway steps
    mode: 19
    twist: {axis: sway, levels: [0.3, -0.3, 0.0, 0.6, -0.6, 0.0], hold: 4.0}
  - name: hold
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 1.5], orientation: [0.0, 0.0, 0.0]}
  - name: yaw steps
    mode: 19
    twist: {axis: yaw, levels: [0.5, -0.5, 0.0, 1.0, -1.0, 0.0], hold: 4.0}
  - name: hold
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 1.5], orientation: [0.0, 0.0, 0.0]}
  - name: yaw PRBS
    mode: 19
    twist: {axis: yaw, prbs: {amplitude: 1.0, bit: 0.5, order: 5}}
    note: 31 bits of ±0.2 rad/s, 0.5 s each
  - name: hold deeper
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 2.0], orientation: [0.0, 0.0, 0.0]}
  - name: yaw doublet
    mode: 20
    trim: buoyancy
    twist: {axis: yaw, levels: [0.4, -0.4, -0.4, 0.4, 0.0], hold: 1.5}
    note: open loop, 2 N·m — yaw rates beyond mode 19's 0.2 rad/s (linear against quadratic yaw damping)
  - name: hold
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 1.5], orientation: [0.0, 0.0, 0.0]}
  - name: sway PRBS
    mode: 19
    twist: {axis: sway, prbs: {amplitude: 0.5, bit: 0.5, order: 6}}
  - name: hold deeper
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 2.0], orientation: [0.0, 0.0, 0.0]}
    note: the open-loop doublets start at 2 m (an error of the buoyancy trim makes the vehicle rise or sink)
  - name: roll doublet
    mode: 20
    trim: buoyancy
    twist: {axis: roll, levels: [0.2, -0.2, -0.2, 0.2, 0.0], hold: 1.0}
    note: short (weak roll restoring moment); the hold after it rights the vehicle
  - name: hold deeper
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 2.0], orientation: [0.0, 0.0, 0.0]}
  - name: pitch doublet
    mode: 20
    trim: buoyancy
    twist: {axis: pitch, levels: [0.2, -0.2, -0.2, 0.2, 0.0], hold: 1.0}
  - name: hold
    mode: 11
    duration: 12.0
    waypoint: {position: [0.0, 0.0, 1.5], orientation: [0.0, 0.0, 0.0]}
  - name: free ascent and rest
    mode: 0
    duration: 30.0
    note: zero thrust; the steady ascent (net buoyancy against heave damping), then floating still (seed §5.4)
