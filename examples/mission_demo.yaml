# Take off, widen the formation, fly an upward helix, come back over the origin, land
# (blf-run config/mission_demo.yaml --mission examples/mission_demo.yaml --out runs/mission).
# Times are the run's (s); each command is admitted by a prediction before it is flown.
commands:
  - {at: 0.5, command: takeoff, height: 1.5, duration: 4.0}
  - {at: 5.0, command: formation, duration: 4.0,
     offsets: [[1.5, 0.0, 0.0], [-0.75, 1.299038105676658, 0.0], [-0.75, -1.299038105676658, 0.0]]}
  - {at: 10.0, command: follow, relative: true, blend: 4.0,
     path: {x: {sines: [[2.0, 0.5, 0.0]]}, y: {sines: [[2.0, 0.5, 1.5707963267948966]]}, z: {rate: 0.05}}}
  - {at: 28.0, command: go_to, centre: [0.0, 0.0, 1.5], speed: 0.8}
  - {at: 42.0, command: land, duration: 5.0}
