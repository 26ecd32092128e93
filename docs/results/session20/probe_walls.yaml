# The paper's Robotarium setup (HGP-RL, IROS 2024, Sec. V): 3 robots, 3.2 m x 2 m, AP at the centre.
name: probe-walls
seed: 7
ticks: 300
dt: 0.033
clock: lockstep
speed: 1.0
arena: {x: [-1.6, 1.6], y: [-1.0, 1.0]}
access_points:
  - {id: ap0, position: [1.1, 0.4], rssi_d0: -20.0, path_loss_exponent: 3.0}
radio:
  shadowing_std: 2.0
  shadowing_correlation: 0.5
  multipath_std: 2.0
  quantize: true
  walls:
    - {from: [-0.5, -1.0], to: [-0.5, 0.4], loss_db: 6.0}
    - {from: [0.6, -0.3], to: [0.6, 1.0], loss_db: 4.0}
robots:
  count: 3
  start: random
  heading: same
  max_speed: 0.2
  diameter: 0.11
sensors:
  compass_std: 0.0
  odometry_drift_std: 0.0
agent:
  behavior: random_walk
  warmup_samples: 10
metrics: {warmup_ticks: 30}
network:
  listen: ["tcp/127.0.0.1:0"]
  connect: []
  multicast: false
