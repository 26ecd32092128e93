# The HGP-RL paper's own lab recordings (../shared/data/hgprl-lab, copied in tests/data): three
# TurtleBot2s in a 10 m x 13 m lab, one AP, no ground truth. The world plays the readings, one per
# tick; the agents are the usual processes (behaviour `recorded`: they cannot steer).
name: hgprl-lab
dt: 0.5
arena: {x: [-5.0, 5.0], y: [-6.5, 6.5]}
metrics: {warmup_ticks: 10}
world:
  recording:
    files: [../tests/data/hgprl-lab/tb2_0.csv, ../tests/data/hgprl-lab/tb2_1.csv, ../tests/data/hgprl-lab/tb2_2.csv]
