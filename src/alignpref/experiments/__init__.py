"""Experiments: the paper's sweeps over seeds and policies, their figures and summaries."""
