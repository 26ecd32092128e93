# Robust fusion (faults.byzantine, README "Robots that lie"): 5 robots in the paper's 4 m x 3 m
# arena for 30 s at 10 Hz, random starts; the lie is added with --set, e.g.
#   --set faults.byzantine.robot=r4 --set faults.byzantine.d0_offset_db=20
name: byzantine
seed: 7
ticks: 300
dt: 0.1
clock: lockstep
speed: 1.0
arena: {x: [-2.0, 2.0], y: [-1.5, 1.5]}
access_points:
  - {id: ap0, position: [0.0, 0.0], rssi_d0: -20.0, path_loss_exponent: 3.0}
radio:
  shadowing_std: 2.0
  shadowing_correlation: 0.0
  multipath_std: 2.0
  quantize: false
robots:
  count: 5
  start: random
  heading: same
  max_speed: 0.2
  diameter: 0.11
agent:
  behavior: random_walk
metrics: {warmup_ticks: 30}
faults:
  byzantine: null
