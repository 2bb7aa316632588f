"""Training of the bundled RNW baseline: data loading, recipes, the loop, checkpoints, distributed runs."""
