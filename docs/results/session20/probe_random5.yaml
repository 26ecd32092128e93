# The paper's Robotarium setup (HGP-RL, IROS 2024, Sec. V): 3 robots, 3.2 m x 2 m, AP at the centre.
name: probe-random5
seed: 7
ticks: 300
dt: 0.033
clock: lockstep
speed: 1.0
arena: {x: [-1.6, 1.6], y: [-1.0, 1.0]}
access_points:
  - {id: ap0, position: [-0.7, 0.3], rssi_d0: -20.0, path_loss_exponent: 3.0}
radio:
  shadowing_std: 2.0
  shadowing_correlation: 0.5
  multipath_std: 2.0
  quantize: true
robots:
  count: 5
  start: random
  heading: random
  max_speed: 0.2
  diameter: 0.11
sensors:
  compass_std: 0.05
  odometry_drift_std: 0.0
agent:
  behavior: random_walk
  warmup_samples: 10
metrics: {warmup_ticks: 30}
network:
  listen: ["tcp/127.0.0.1:0"]
  connect: []
  multicast: false
