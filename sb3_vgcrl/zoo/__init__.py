"""The rl-zoo layer over the SB3 extension: hyperparameter files and presets (``hyperparams``, ``presets``), run
folders (``runs``), and the ``train``, ``enjoy``, ``evaluate`` and ``plot`` commands with what they share (``cli``,
``plots``, ``tracking``, ``run_metrics``). The extension never imports it."""
