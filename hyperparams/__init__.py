"""The rl-zoo YAML hyperparameter files, shipped inside the package as ``sb3_equivariant.hyperparams``."""
