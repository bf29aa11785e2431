"""Experiments over many runs, above the rl-zoo layer: grids (``sweep``), hyperparameter searches (``tune``) and
the paper's Table 5 layout of their results (``table``)."""
