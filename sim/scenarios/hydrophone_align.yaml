# Seed §9.2, the hydrophone alignment mode (mode 40, docs/alignment.md): an emulated pinger on the floor (4 m deep)
# pings every 2 s with 2° of noise, dropouts and outliers (sim/targets.py, angles from the plant's true pose); the
# vehicle turns to face it, then is asked (align_approach) to approach it at 2 m depth and stops above it.
name: hydrophone_align
description: seed §9.2 — face the pinger, then approach it at 2 m depth
duration: 40.0
seed: 1
start:
  position: [0.0, 0.0, 1.0]
  orientation: [0.0, 0.0, 0.0]
mode: 40                  # align (this stack's mode number; SONIA's table has none)
events: {kill_switch: 0.0, set_mode: 0.5}
pinger:
  position: [4.0, 2.0, 4.0]   # m, NED: 26.6° to starboard, 4.5 m away, on the floor
  period: 2.0                 # s between pings
  start: 1.0
  noise_deg: 2.0
  dropout: 0.1
  outlier: 0.15               # reflections: a ping from a random direction
align_approach: {t: 12.0, depth: 2.0}   # /proc_control/align_approach: approach at 2 m depth from t = 12 s
disturbances: {enabled: true}
