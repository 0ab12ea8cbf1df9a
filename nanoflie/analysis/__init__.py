"""Metrics, trajectories, dataset readers and the figures of a run."""
