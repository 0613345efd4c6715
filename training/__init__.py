"""RL side of cfsr-gym: ``cfsr-train`` (:mod:`training.train`), ``cfsr-evaluate`` (:mod:`training.evaluate`),
the agents behind SB3's ``predict`` (:mod:`training.agents`), plots (:mod:`training.plots`),
hyperparameter YAML (``training/hyperparams``) and the bundled baselines
(``training/baselines``)."""
