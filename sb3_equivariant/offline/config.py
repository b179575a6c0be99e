"""``hyperparams/dt.yml``: per-env collection settings and Decision Transformer training settings."""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from sb3_equivariant.errors import UserError
from sb3_equivariant.files import package_file

#: What ``collect`` records: the expert's episodes, the medium agent's, a random policy's, or half medium, half expert
QUALITIES = ("expert", "medium", "random", "medium-expert")
#: The Decision Transformers: the standard one (trivial group) and the equivariant one (the env's group)
MODELS = ("dt", "equiv-dt")

#: Training defaults after the original Decision Transformer (Chen et al., 2021)
DEFAULTS = {
    "hidden": 128,
    "n_layers": 3,
    "n_heads": 1,
    "dropout": 0.1,
    "timestep_embedding": False,
    "context": 20,
    "batch_size": 64,
    "learning_rate": 1e-4,
    "weight_decay": 1e-4,
    "warmup_steps": 10_000,
    "grad_clip": 0.25,
    "return_scale": 1000.0,
    "target_return": None,  # default: the dataset's best episode return
    "max_episode_steps": 1000,
    "eval_freq": 1000,
    "eval_episodes": 10,
    "threshold": None,  # evaluation return whose first reach is reported (gradient steps to threshold)
}


#: What each setting is, for the command line's help
HELP = {
    "hidden": "width of the model (a multiple of the group order for equiv-dt)",
    "n_layers": "transformer blocks",
    "n_heads": "attention heads",
    "dropout": "dropout probability",
    "context": "K: timesteps of (return-to-go, state, action) the model attends to",
    "batch_size": "windows per gradient step",
    "learning_rate": "AdamW learning rate",
    "weight_decay": "AdamW weight decay",
    "warmup_steps": "gradient steps of linear learning-rate warm-up",
    "grad_clip": "gradient-norm clipping",
    "return_scale": "returns-to-go are divided by this",
    "target_return": "return the rollouts are conditioned on (none: the dataset's best episode return)",
    "max_episode_steps": "longest episode (size of the timestep embedding)",
    "eval_freq": "gradient steps between evaluations (and one at the end)",
    "eval_episodes": "rollouts per evaluation",
    "threshold": "evaluation return whose first reach is reported (gradient steps to threshold)",
}
#: What each setting must be: ``positive``, ``non-negative``, ``fraction`` (0 <= x < 1) or ``finite``; integers where
#: the default is one
LIMITS = {
    "hidden": "positive",
    "n_layers": "positive",
    "n_heads": "positive",
    "dropout": "fraction",
    "context": "positive",
    "batch_size": "positive",
    "learning_rate": "positive",
    "weight_decay": "non-negative",
    "warmup_steps": "non-negative",
    "grad_clip": "positive",
    "return_scale": "positive",
    "target_return": "finite",
    "max_episode_steps": "positive",
    "eval_freq": "positive",
    "eval_episodes": "positive",
    "threshold": "finite",
}
_TESTS = {
    "positive": (lambda v: v > 0, " > 0"),
    "non-negative": (lambda v: v >= 0, " >= 0"),
    "fraction": (lambda v: 0 <= v < 1, " in [0, 1)"),
    "finite": (lambda v: True, ""),
}


def check_setting(key: str, value):
    """
    A DT setting, checked against ``LIMITS``; ``UserError`` naming the setting and what it must be.

    :param key: The setting
    :param value: Its value (``None`` keeps the default)
    :return: The value
    """
    if value is None or key not in LIMITS:
        return value
    test, what = _TESTS[LIMITS[key]]
    integer = isinstance(DEFAULTS[key], int) and not isinstance(DEFAULTS[key], bool)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not math.isfinite(value) or not test(value) or (integer and value != int(value)):
        raise UserError(f"{key} must be {'an integer' if integer else 'a finite number'}{what}, not {value!r}")
    return int(value) if integer else value


def dt_entry(env_id: str, conf: Path | None = None) -> dict:
    """
    An env's entry of the DT YAML file.

    :param env_id: Environment id
    :param conf: YAML file (default: the package's ``hyperparams/dt.yml``)
    """
    conf = Path(conf or package_file("dt.yml"))
    if not conf.is_file():
        raise FileNotFoundError(f"no DT YAML file {conf}")
    try:
        entries = yaml.safe_load(conf.read_text()) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise UserError(f"{conf} is not a readable YAML file: {' '.join(str(error).split())}") from None
    if not isinstance(entries, dict):
        raise UserError(f"{conf} is not a DT YAML file: it must map env ids to their settings")
    if env_id not in entries:
        raise UserError(f"{conf} has no entry for {env_id}; it has {', '.join(map(str, entries)) or 'none'}")
    if not isinstance(entries[env_id], dict):
        raise UserError(f"{conf}'s entry for {env_id} is not a mapping of settings to values")
    return dict(entries[env_id])


def dt_settings(env_id: str, conf: Path | None = None, **overrides) -> dict:
    """
    Training settings: ``DEFAULTS``, updated by the env's entry, updated by the non-``None`` ``overrides``.

    :param env_id: Environment id
    :param conf: YAML file
    :param overrides: Settings given on the command line
    """
    entry = dt_entry(env_id, conf)
    entry.pop("collect", None)
    unknown = set(entry) - set(DEFAULTS)
    if unknown:
        raise UserError(f"unknown DT settings {sorted(unknown)} for {env_id}; known: {', '.join(DEFAULTS)}")
    settings = {**DEFAULTS, **entry}
    settings.update({k: v for k, v in overrides.items() if v is not None})
    return {key: check_setting(key, value) for key, value in settings.items()}
