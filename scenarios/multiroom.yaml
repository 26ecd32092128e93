# Rooms and a corridor, the lab's flavour: six 2 m x 1.5 m rooms off a 1 m corridor, 0.6 m
# doorways, 4 dB interior walls; the AP in the top middle room, the robots starting in three
# others; correlated shadowing (1 m), whole-dBm RSSI, a little odometry drift and compass noise.
name: multiroom
seed: 7
ticks: 900
dt: 0.033
clock: lockstep
speed: 1.0
arena: {x: [-3.0, 3.0], y: [-2.0, 2.0]}
access_points:
  - {id: ap0, position: [0.0, 1.3], rssi_d0: -20.0, path_loss_exponent: 3.0}
radio:
  shadowing_std: 3.0
  shadowing_correlation: 1.0
  multipath_std: 2.0
  quantize: true
  walls:
    # the corridor's sides (y = +-0.5), a doorway in front of each room
    - {from: [-3.0, 0.5], to: [-2.3, 0.5], loss_db: 4.0}
    - {from: [-1.7, 0.5], to: [-0.3, 0.5], loss_db: 4.0}
    - {from: [0.3, 0.5], to: [1.7, 0.5], loss_db: 4.0}
    - {from: [2.3, 0.5], to: [3.0, 0.5], loss_db: 4.0}
    - {from: [-3.0, -0.5], to: [-2.3, -0.5], loss_db: 4.0}
    - {from: [-1.7, -0.5], to: [-0.3, -0.5], loss_db: 4.0}
    - {from: [0.3, -0.5], to: [1.7, -0.5], loss_db: 4.0}
    - {from: [2.3, -0.5], to: [3.0, -0.5], loss_db: 4.0}
    # between the rooms (x = +-1)
    - {from: [-1.0, 0.5], to: [-1.0, 2.0], loss_db: 4.0}
    - {from: [1.0, 0.5], to: [1.0, 2.0], loss_db: 4.0}
    - {from: [-1.0, -2.0], to: [-1.0, -0.5], loss_db: 4.0}
    - {from: [1.0, -2.0], to: [1.0, -0.5], loss_db: 4.0}
robots:
  count: 3
  start: [[-2.0, -1.3, 0.6], [2.0, -1.3, 0.6], [-2.0, 1.3, 0.6]]
  heading: same
  max_speed: 0.2
  diameter: 0.11
sensors:
  compass_std: 0.03
  odometry_drift_std: 0.01
agent:
  behavior: random_walk
  warmup_samples: 10
  # the one default estimator: no building settings (docs/RESULTS.md, section 11)
metrics: {warmup_ticks: 30}
network:
  listen: ["tcp/127.0.0.1:0"]
  connect: []
  multicast: false
