# A 2 m square at 1 m depth, a rounded corner, a relative 350° yaw turned the long way, then back home.
start: {position: [0, 0, 0.5], orientation: [0, 0, 0]}
interpolation: 0
waypoints:
  - {position: [2, 0, 1], orientation: [0, 0, 0], frame: 0, speed: 0, fine: 0.0, rotation: true}
  - {position: [2, 2, 1], orientation: [0, 0, 90], frame: 0, speed: 1, fine: 0.3, rotation: true}
  - {position: [0, 2, 1], orientation: [0, 0, 180], frame: 0, speed: 0, fine: 0.0, rotation: true}
  - {position: [0, 0, 0], orientation: [0, 0, 350], frame: 1, speed: 2, fine: 0.0, rotation: false}
  - {position: [0, 0, 0.5], orientation: [0, 0, 0], frame: 0, speed: 0, fine: 0.0, rotation: true}
