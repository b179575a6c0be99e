"""``hyperparams/dt.yml``: per-env collection settings and Decision Transformer training settings."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.entries import yaml_entry
from sb3_equivariant.files import package_file

#: What ``collect`` records: the expert's episodes, the medium agent's, a random policy's, or half medium, half expert
QUALITIES = ("expert", "medium", "random", "medium-expert")
#: The Decision Transformers: the standard one (trivial group) and the equivariant one (the env's group)
MODELS = ("dt", "equiv-dt")


def _setting(default: Any, limit: str | None, help_text: str) -> Any:
    """
    A field of ``DTSettings``.

    :param default: Its value unless dt.yml or the user gives one
    :param limit: What it must be: ``positive``, ``non-negative``, ``fraction`` (0 <= x < 1) or ``finite`` (an integer
        where the default is one); ``None``: unchecked
    :param help_text: What it is (its command-line help)
    """
    return field(default=default, metadata={"limit": limit, "help": help_text})


@dataclass(frozen=True)
class DTSettings:
    """
    How a Decision Transformer is trained and evaluated (``dt-train``, each run of ``dt-compare``), checked when made:
    a setting outside its limits is a ``UserError`` naming it and what it must be. The defaults are the original
    Decision Transformer's (Chen et al., 2021); ``for_env`` updates them by an env's ``hyperparams/dt.yml`` entry, then
    by the user's ``DTChanges``. The fields (``to_dict``) are the ``settings`` of ``result.json``.
    """

    hidden: int = _setting(128, "positive", "width of the model (a multiple of the group order for equiv-dt)")
    n_layers: int = _setting(3, "positive", "transformer blocks")
    n_heads: int = _setting(1, "positive", "attention heads")
    dropout: float = _setting(0.1, "fraction", "dropout probability")
    timestep_embedding: bool = _setting(False, None, "add an (invariant) timestep embedding")
    context: int = _setting(20, "positive", "K: timesteps of (return-to-go, state, action) the model attends to")
    batch_size: int = _setting(64, "positive", "windows per gradient step")
    learning_rate: float = _setting(1e-4, "positive", "AdamW learning rate")
    weight_decay: float = _setting(1e-4, "non-negative", "AdamW weight decay")
    warmup_steps: int = _setting(10_000, "non-negative", "gradient steps of linear learning-rate warm-up")
    grad_clip: float = _setting(0.25, "positive", "gradient-norm clipping")
    return_scale: float = _setting(1000.0, "positive", "returns-to-go are divided by this")
    target_return: float | None = _setting(
        None, "finite", "return the rollouts are conditioned on (none: the dataset's best episode return)"
    )
    max_episode_steps: int = _setting(1000, "positive", "longest episode (size of the timestep embedding)")
    eval_freq: int = _setting(1000, "positive", "gradient steps between evaluations (and one at the end)")
    eval_episodes: int = _setting(10, "positive", "rollouts per evaluation")
    threshold: float | None = _setting(
        None, "finite", "evaluation return whose first reach is reported (gradient steps to threshold)"
    )

    def __post_init__(self) -> None:
        for key, value in vars(self).items():
            object.__setattr__(self, key, check_setting(key, value))

    @classmethod
    def for_env(cls, env_id: str, conf: Path | None = None, changes: DTChanges | None = None) -> DTSettings:
        """
        The defaults, updated by the env's entry of the DT YAML file, updated by ``changes``.

        :param env_id: Environment id
        :param conf: YAML file (default: the package's ``hyperparams/dt.yml``)
        :param changes: Settings given by the user
        """
        entry = dt_entry(env_id, conf)
        entry.pop("collect", None)
        unknown = set(entry) - set(DEFAULTS)
        if unknown:
            raise UserError(f"unknown DT settings {sorted(unknown)} for {env_id}; known: {', '.join(DEFAULTS)}")
        return cls(**{**entry, **(changes.values if changes is not None else {})})

    def to_dict(self) -> dict[str, Any]:
        """Every setting, in the order of the fields."""
        return dataclasses.asdict(self)

    @property
    def max_timestep(self) -> int | None:
        """The size of the timestep embedding (``max_episode_steps``), or ``None`` without one."""
        return self.max_episode_steps if self.timestep_embedding else None


_FIELDS = dataclasses.fields(DTSettings)
DTSettings.__doc__ = (DTSettings.__doc__ or "") + "".join(
    f"\n    :param {f.name}: {f.metadata['help'][0].upper()}{f.metadata['help'][1:]}" for f in _FIELDS
)
#: Every setting's default (``DTSettings``' field defaults)
DEFAULTS: dict[str, Any] = {f.name: f.default for f in _FIELDS}
#: What each setting is, for the command line's help
HELP: dict[str, str] = {f.name: f.metadata["help"] for f in _FIELDS}
#: What each checked setting must be: ``positive``, ``non-negative``, ``fraction`` (0 <= x < 1) or ``finite``; integers
#: where the default is one
LIMITS: dict[str, str] = {f.name: f.metadata["limit"] for f in _FIELDS if f.metadata["limit"] is not None}
_TESTS = {
    "positive": (lambda v: v > 0, " > 0"),
    "non-negative": (lambda v: v >= 0, " >= 0"),
    "fraction": (lambda v: 0 <= v < 1, " in [0, 1)"),
    "finite": (lambda v: True, ""),
}


def check_setting(key: str, value: Any) -> Any:
    """
    A DT setting, checked against ``LIMITS``; ``UserError`` naming the setting and what it must be.

    :param key: The setting
    :param value: Its value (``None`` only where the default is ``None``)
    :return: The value (an ``int`` where the default is one)
    """
    if key not in LIMITS or (value is None and DEFAULTS[key] is None):
        return value
    test, what = _TESTS[LIMITS[key]]
    integer = isinstance(DEFAULTS[key], int) and not isinstance(DEFAULTS[key], bool)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not math.isfinite(value) or not test(value) or (integer and value != int(value)):
        raise UserError(f"{key} must be {'an integer' if integer else 'a finite number'}{what}, not {value!r}")
    return int(value) if integer else value


@dataclass(frozen=True)
class DTChanges:
    """
    The ``DTSettings`` a user gives (the options of ``dt-train`` and ``dt-compare``, or keyword arguments of
    ``dt_train`` and ``dt_compare``), checked when made: known settings, values within their limits.
    ``DTSettings.for_env`` takes the others from the env's dt.yml entry, then the defaults.

    :param values: Setting to value; a ``None`` (an option not given) is left out
    """

    values: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        given = {key: value for key, value in self.values.items() if value is not None}
        unknown = sorted(set(given) - set(DEFAULTS))
        if unknown:
            raise UserError(f"unknown DT settings {unknown}; known: {', '.join(DEFAULTS)}")
        object.__setattr__(self, "values", MappingProxyType({key: check_setting(key, value) for key, value in given.items()}))

    def options(self) -> list[str]:
        """The ``dt-train`` options that give these settings (a flag for a true ``timestep_embedding``)."""
        options = []
        for key, value in self.values.items():
            option = f"--{key.replace('_', '-')}"
            if value is True:
                options.append(option)
            elif value is not False:
                options += [option, str(value)]
        return options


def as_changes(changes: DTChanges | None, values: Mapping[str, Any]) -> DTChanges:
    """
    The settings a user gave to ``dt_train`` or ``dt_compare``: ``changes``, or keyword arguments; not both.

    :param changes: The ``DTChanges`` (the command line's)
    :param values: Settings given as keyword arguments
    """
    if changes is not None and values:
        raise TypeError(f"DT settings given twice: as changes and as keyword arguments ({', '.join(values)}); give one")
    return changes if changes is not None else DTChanges(values)


def dt_entry(env_id: str, conf: Path | None = None) -> dict:
    """
    An env's entry of the DT YAML file.

    :param env_id: Environment id
    :param conf: YAML file (default: the package's ``hyperparams/dt.yml``)
    :raises UserError: for a file that is missing, unreadable or not a mapping, or no entry for the env
    """
    return dict(yaml_entry(Path(conf or package_file("dt.yml")), env_id, kind="a DT"))
