# Load test (issue on real time at scale): 10 m x 10 m, 50 robots at 10 Hz, AP at the centre.
# Above 5 robots the processes are clients of one router (network.mode defaults to client).
name: scale-10x10-50robots
seed: 7
ticks: 300
dt: 0.1
clock: lockstep
speed: 1.0
arena: {x: [-5.0, 5.0], y: [-5.0, 5.0]}
access_points:
  - {id: ap0, position: [0.0, 0.0], rssi_d0: -20.0, path_loss_exponent: 3.0}
radio:
  shadowing_std: 2.0
  shadowing_correlation: 0.0
  multipath_std: 2.0
  quantize: false
robots:
  count: 50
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
