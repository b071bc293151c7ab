# Relative moves as a mission would send them, fifth-order interpolation.
# Relative positions are in the previous waypoint's body frame (x forward, y starboard, z down).
start: {position: [0, 0, 1], orientation: [0, 0, 0]}
interpolation: 2
waypoints:
  - {position: [2, 0, 0], orientation: [0, 0, 90], frame: 1}       # 2 m forward, then face starboard
  - {position: [1.5, 0, 0], orientation: [0, 0, 0], frame: 2}      # 1.5 m forward (now east), face north again
  - {position: [0, 0, 2], orientation: [0, 0, 0], frame: 4}        # stay, go to 2 m depth
  - {position: [0, 0, 1], orientation: [0, 0, -90], frame: 3, speed: 2}   # back above the start, turn to port
