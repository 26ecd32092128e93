"""Experiments on top of the runtime: benchmarks, the in-process simulation, replay of recorded data."""
