# Informative motion (beyond the paper): each robot drives around its current AP estimate to sample near the source.
name: source-seek
seed: 7
ticks: 300
dt: 0.033
clock: lockstep
speed: 1.0
arena: {x: [-1.6, 1.6], y: [-1.0, 1.0]}
access_points:
  - {id: ap0, position: [0.0, 0.0], rssi_d0: -20.0, path_loss_exponent: 3.0}
radio:
  shadowing_std: 2.0
  shadowing_correlation: 0.0
  multipath_std: 2.0
  quantize: false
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
  behavior: source_seek
  warmup_samples: 10
metrics: {warmup_ticks: 30}
network:
  listen: ["tcp/127.0.0.1:0"]
  connect: []
  multicast: false
