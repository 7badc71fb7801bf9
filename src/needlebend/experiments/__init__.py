"""Experiments: the ground-truth insertion simulator, tissue presets, the dataset format,
simulated experiments, the evaluation protocols of Rossa et al. and Lehmann et al., and reports."""
