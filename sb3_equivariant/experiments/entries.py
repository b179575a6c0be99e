"""
rl_zoo3's YAML files as a comparison reads them: the package's file per algorithm, one env's entry, the user's
``--hyperparams`` overrides applied to it, and the threshold its callbacks configure.
"""

from __future__ import annotations

import ast
from pathlib import Path

import gymnasium as gym
import yaml

from sb3_equivariant.errors import UserError
from sb3_equivariant.extras import MissingExtra
from sb3_equivariant.files import package_file


def default_conf(algo: str) -> Path:
    """The package's YAML file for an algorithm (``UserError`` naming those there are if it has none)."""
    conf = package_file(f"{algo}.yml")
    if not conf.is_file():
        known = sorted(p.stem for p in conf.parent.glob("*.yml") if p.stem != "dt")
        raise UserError(f"the package has no YAML file for {algo!r} (it has {', '.join(known)}); pass one with --conf")
    return conf


def check_env(env_id: str) -> None:
    """``UserError`` for an env that gymnasium cannot make here: unknown, or a dependency missing (Box2D)."""
    try:
        gym.make(env_id).close()
    except gym.error.DependencyNotInstalled as error:
        raise MissingExtra(
            f'{env_id} needs a package that is not installed ({error}); for Box2D envs: pip install "sb3-equivariant[box2d]"'
        ) from None
    except gym.error.Error as error:
        raise UserError(f"gymnasium cannot make {env_id!r}: {error}") from None


def yaml_entry(conf: Path, env_id: str) -> dict:
    """
    One env's entry of an rl-zoo YAML file.

    :param conf: The YAML file
    :param env_id: The env id
    """
    conf = Path(conf)
    if not conf.is_file():
        raise FileNotFoundError(f"no YAML file {conf}")
    entries = yaml.safe_load(conf.read_text()) or {}
    if env_id not in entries:
        raise UserError(f"{conf} has no entry for {env_id}; it has {', '.join(entries) or 'none'}")
    return entries[env_id]


def yaml_threshold(entry: dict) -> float | None:
    """The ``CumulativeReturnCallback`` threshold configured in a YAML entry, if any."""
    callbacks = entry.get("callback") or []
    for callback in callbacks if isinstance(callbacks, list) else [callbacks]:
        if isinstance(callback, dict):
            for name, kwargs in callback.items():
                if name.endswith("CumulativeReturnCallback") and kwargs:
                    return kwargs.get("threshold")
    return None


def parse_hyperparams(hyperparams: list[str] | None) -> dict[str, str]:
    """rl_zoo3's ``--hyperparams key:value ...`` as a dict of the (unevaluated) values."""
    pairs = [text.partition(":") for text in hyperparams or []]
    bad = [key + sep + value for key, sep, value in pairs if not sep or not key]
    if bad:
        raise UserError(f"hyperparams must be key:value (as rl_zoo3's --hyperparams), not {', '.join(bad)}")
    return {key: value for key, _, value in pairs}


def changed_entry(entry: dict, overrides: dict[str, str]) -> dict:
    """The YAML entry with rl_zoo3 ``--hyperparams`` overrides, literals (``n_envs:4``) read as Python values."""
    changed = dict(entry)
    for key, value in overrides.items():
        try:
            changed[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):  # an expression rl_zoo3 evaluates, e.g. dict(net_arch=[32])
            changed[key] = value
    return changed
