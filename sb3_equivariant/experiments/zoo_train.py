"""
rl_zoo3's ``train`` with the YAML keys of the package: ``python -m sb3_equivariant.experiments.zoo_train`` takes
exactly rl_zoo3.train's arguments and runs rl_zoo3's own ``train()`` with ``EquivariantExperimentManager``, which
also reads

- ``rollout_buffer_class`` (PPO, A2C): a dotted class path (``sb3_equivariant.buffers.SymmetricRolloutBuffer``) or a
  Python expression, as rl_zoo3 reads ``replay_buffer_class`` (which also takes a dotted class path here), and
  ``rollout_buffer_kwargs`` (``"dict(...)"``);
- symmetric normalisation: ``normalize: symmetric``, or ``symmetric=True`` (and optionally ``group='NAME'``) among
  rl_zoo3's ``normalize`` settings, e.g. ``normalize: "dict(norm_obs=True, norm_reward=False, symmetric=True)"``:
  the envs are wrapped in ``SymmetricVecNormalize`` (the env id's registered group, or ``group``) instead of
  ``VecNormalize``. rl_zoo3 saves the statistics as ``vecnormalize.pkl``; ``rl_zoo3.enjoy`` and ``-i`` (continue
  training) load them as the class they were saved as.

It knows the registered algorithms rl_zoo3 does not (``ppo_mask``, sb3-contrib's MaskablePPO: ``zoo_algorithms``),
and evaluates an algorithm whose ``predict`` takes action masks with sb3-contrib's ``MaskableEvalCallback``, which
gives them. It also evaluates in the env it trains in: rl_zoo3 gives ``env_kwargs`` from the YAML (or ``--hyperparams``) to the
training env only, and its evaluation env is the default one unless ``--eval-env-kwargs`` is given; here the
evaluation env gets them too (``--eval-env-kwargs`` still decides when given).
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import importlib
import inspect
import os
import re
import sys
import types
from collections.abc import Callable
from typing import Any, NoReturn
from unittest import mock

import gymnasium as gym
import rl_zoo3.exp_manager
import rl_zoo3.train
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import get_class_by_name
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.entries import (
    ZOO_YAML_SUFFIXES,
    algorithm_class,
    check_keys,
    check_zoo_yaml_name,
    installed_buffer_keys,
    no_entry,
    read_yaml,
    require_budget,
    zoo_algorithms,
)
from sb3_equivariant.vec_normalize import SymmetricVecNormalize

#: Keys whose string value names a class: a dotted path, or an expression evaluated as rl_zoo3 does
CLASS_KEYS = ("rollout_buffer_class", "replay_buffer_class")
#: Keys whose string value is an expression evaluated as rl_zoo3 does (``"dict(...)"``)
KWARGS_KEYS = ("rollout_buffer_kwargs",)
#: The short form of symmetric normalisation, and what the saved ``config.yml`` keeps of it (rl_zoo3.enjoy evaluates it)
SYMMETRIC = "symmetric"
SYMMETRIC_SETTINGS = "dict(symmetric=True)"
_DOTTED = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)+")


def zoo_eval(key: str, text: str) -> Any:
    """A YAML string evaluated as rl_zoo3 evaluates ``policy_kwargs`` (with the names of its ``exp_manager``)."""
    try:
        return eval(text, vars(rl_zoo3.exp_manager))
    except Exception as error:
        raise UserError(f"{key}: cannot evaluate {text!r}: {type(error).__name__}: {error}") from None


def class_value(key: str, value: Any) -> Any:
    """
    The class a YAML value names: a dotted path (``package.module.Class``), any other string evaluated as rl_zoo3
    does (``"__import__('package.module', fromlist=['Class']).Class"``), anything else as it is.

    :param key: The YAML key, for messages
    :param value: Its value
    """
    if not isinstance(value, str):
        return value
    text = value.strip()
    if not _DOTTED.fullmatch(text):
        return zoo_eval(key, text)
    try:
        return get_class_by_name(text)
    except (ImportError, AttributeError) as error:
        raise UserError(f"{key}: cannot import {text!r}: {error}") from None


class EquivariantExperimentManager(ExperimentManager):
    """
    rl_zoo3's ``ExperimentManager`` that also reads ``rollout_buffer_class``, ``rollout_buffer_kwargs`` and symmetric
    normalisation, and evaluates with the YAML's ``env_kwargs`` (see the module docstring). Takes
    ``ExperimentManager``'s arguments.
    """

    #: Whether ``normalize`` asks for ``SymmetricVecNormalize``, and its group (``None``: the env id's)
    symmetric_normalize: bool = False
    normalize_group: str | None = None
    #: The buffer settings the algorithm's constructor does not take (``installed_buffer_keys``), installed after it
    installed_buffer: dict[str, Any] = {}  # noqa: RUF012  (replaced, never changed in place)

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        self._check_entry_exists()
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        self._check_hyperparameters(hyperparams)
        if isinstance(hyperparams.get("normalize"), str) and hyperparams["normalize"].strip() == SYMMETRIC:
            # saved as settings rl_zoo3.enjoy can evaluate (it evaluates a string ``normalize``)
            hyperparams["normalize"] = saved_hyperparams["normalize"] = SYMMETRIC_SETTINGS
        return hyperparams, saved_hyperparams

    def _entry_name(self) -> str:
        return f"{self.config}'s entry for {self.env_name.gym_id}"

    def _check_entry_exists(self) -> None:
        """``UserError`` for a YAML file that is not one, or has no entry for the env (nor an atari or default one)."""
        if not str(self.config).endswith(ZOO_YAML_SUFFIXES):
            return
        entries = read_yaml(self.config)
        env_id = self.env_name.gym_id
        if env_id not in entries and "default" not in entries and not (self._is_atari and "atari" in entries):
            raise no_entry(self.config, env_id, entries)

    def _check_hyperparameters(self, hyperparams: dict[str, Any]) -> None:
        """
        ``UserError`` (before any folder or env is created) for a key that neither rl_zoo3 nor the algorithm takes, an
        unknown policy name, or an entry without ``n_timesteps``.
        """
        given = self.custom_hyperparams or {}
        check_keys(self.algo, given, "--hyperparams")
        check_keys(self.algo, {k: v for k, v in hyperparams.items() if k not in given}, self._entry_name())
        require_budget(hyperparams, self._entry_name(), "-n")
        policy, cls = hyperparams.get("policy"), algorithm_class(self.algo)
        if isinstance(policy, str) and "." not in policy and policy not in cls.policy_aliases:
            raise UserError(
                f"{self._entry_name()}: {cls.__name__} has no policy {policy!r}; it has {', '.join(cls.policy_aliases)}"
            )

    def _preprocess_normalization(self, hyperparams: dict[str, Any]) -> dict[str, Any]:
        hyperparams = super()._preprocess_normalization(hyperparams)
        # a copy: a YAML mapping is also the saved config's, which keeps the two keys
        self.normalize_kwargs = dict(self.normalize_kwargs)
        self.symmetric_normalize = bool(self.normalize_kwargs.pop("symmetric", False))
        self.normalize_group = self.normalize_kwargs.pop("group", None)
        if self.normalize_group is not None and not self.symmetric_normalize:
            raise UserError("normalize: group=... is for symmetric normalisation; add symmetric=True")
        return hyperparams

    def _preprocess_hyperparams(
        self, hyperparams: dict[str, Any]
    ) -> tuple[dict[str, Any], Callable | None, list[BaseCallback], Callable | None]:
        for key in CLASS_KEYS:
            if key in hyperparams:
                hyperparams[key] = class_value(key, hyperparams[key])
        for key in KWARGS_KEYS:
            if isinstance(hyperparams.get(key), str):
                hyperparams[key] = zoo_eval(key, hyperparams[key])
        # a buffer the algorithm's constructor has no option for is installed once the model is built
        self.installed_buffer = {key: hyperparams.pop(key) for key in installed_buffer_keys(self.algo) if key in hyperparams}
        processed = super()._preprocess_hyperparams(hyperparams)
        if self._eval_env_kwargs_args is None:  # rl_zoo3 gives the YAML's env_kwargs to the training env only
            self.eval_env_kwargs = self.env_kwargs
        return processed

    def setup_experiment(self) -> tuple[BaseAlgorithm, dict[str, Any]] | None:
        try:
            made = super().setup_experiment()
        except UserError:
            raise
        except ValueError as error:  # the env, buffers and policy refuse the settings (a group that does not fit)
            raise UserError(f"{self.algo} on {self.env_name}: {' '.join(str(error).split())}") from None
        if made is not None and self.installed_buffer.get("rollout_buffer_class") is not None:
            from sb3_equivariant.recurrent_buffer import install_rollout_buffer

            buffer = self.installed_buffer
            install_rollout_buffer(made[0], buffer["rollout_buffer_class"], **(buffer.get("rollout_buffer_kwargs") or {}))
        return made

    def create_callbacks(self) -> None:
        if "action_masks" not in inspect.signature(algorithm_class(self.algo).predict).parameters:
            super().create_callbacks()
            return
        from sb3_contrib.common.maskable.callbacks import MaskableEvalCallback

        # rl_zoo3's evaluation predicts without the masks, with actions the masked policy never learnt to avoid
        with mock.patch.object(rl_zoo3.exp_manager, "EvalCallback", MaskableEvalCallback):
            super().create_callbacks()

    def saved_statistics(self) -> str:
        """Where rl_zoo3 looks for the statistics of the agent training continues from (``-i``)."""
        return os.path.join(os.path.dirname(self.trained_agent), self.env_name, "vecnormalize.pkl")

    def _maybe_normalize(self, env: VecEnv, eval_env: bool) -> VecEnv:
        if not self.symmetric_normalize:
            return super()._maybe_normalize(env, eval_env)
        if os.path.exists(self.saved_statistics()):
            env = super()._maybe_normalize(env, eval_env)  # loaded as the class they were saved as
            if not isinstance(env, SymmetricVecNormalize):
                raise UserError(
                    f"{self.saved_statistics()} holds plain VecNormalize statistics, and normalize asks for symmetric "
                    "ones: continue without symmetric=True, or train from scratch"
                )
            return env
        kwargs = dict(self.normalize_kwargs, group=self.normalize_group)
        if eval_env:  # as rl_zoo3's: no reward normalisation, statistics synced from the training env, never updated
            kwargs.update(norm_reward=False, training=False)
        if self.verbose > 0:
            print(f"Symmetric normalization activated: {kwargs}")
        return SymmetricVecNormalize(env, **kwargs)


def experiment_manager(manager: type[ExperimentManager]) -> contextlib.AbstractContextManager:
    """Within the block, ``rl_zoo3.train.train()`` builds its experiment with ``manager``."""
    return mock.patch.object(rl_zoo3.train, "ExperimentManager", manager)


class _ZooParser(argparse.ArgumentParser):
    """
    rl_zoo3's parser, with every option's default in its help, its errors in one line (exit code 2), and the
    arguments checked once parsed: the env is registered, the YAML file and the trained agent exist.
    """

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", argparse.ArgumentDefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")

    def parse_known_args(self, args=None, namespace=None):
        try:
            return super().parse_known_args(args, namespace)
        except (SyntaxError, NameError, TypeError, ValueError, AttributeError) as error:
            # rl_zoo3 evaluates --hyperparams, --env-kwargs, ... values as Python while it parses them
            self.error(f"an option's value (--hyperparams, --env-kwargs, ... take key:value, the value in Python): "
                       f"{type(error).__name__}: {error}")  # fmt: skip

    def parse_args(self, args=None, namespace=None):
        parsed = super().parse_args(args, namespace)
        check_arguments(parsed)
        return parsed


def check_arguments(args: argparse.Namespace) -> None:
    """
    ``UserError`` for rl_zoo3.train arguments it would fail on with a traceback: an env id not registered (after the
    ``--gym-packages`` are imported), a YAML file or a trained agent (``-i``) that is not there.

    :param args: rl_zoo3.train's parsed arguments
    """
    for module in args.gym_packages:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise UserError(f"--gym-packages {module}: cannot import it ({error})") from None
    if args.env not in gym.registry:
        close = difflib.get_close_matches(args.env, list(gym.registry), n=1)
        hint = f"; did you mean {close[0]}?" if close else " (gymnasium.pprint_registry() lists them)"
        raise UserError(f"{args.env} is not a registered env id{hint}")
    conf = args.conf_file
    if conf is not None and str(conf).endswith((".yml", ".yaml", ".py")) and not os.path.isfile(conf):
        raise UserError(f"no YAML file {conf}" if not str(conf).endswith(".py") else f"no file {conf}")
    if conf is not None and os.path.isfile(conf) and not str(conf).endswith(".py"):
        check_zoo_yaml_name(conf, "-conf/--conf-file")
    agent = args.trained_agent
    if agent and not (agent.endswith(".zip") and os.path.isfile(agent)):
        raise UserError(f"-i/--trained-agent {agent}: no such model file (a .zip that rl_zoo3 or SB3 saved)")


def _zoo_parser() -> contextlib.AbstractContextManager:
    """Within the block, ``rl_zoo3.train.train()`` builds ``_ZooParser``."""
    parsers = types.SimpleNamespace(**{**vars(argparse), "ArgumentParser": _ZooParser})
    return mock.patch.object(rl_zoo3.train, "argparse", parsers)


def main(argv: list[str] | None = None, prog: str | None = None) -> None:
    """
    rl_zoo3's ``train`` with ``EquivariantExperimentManager``.

    :param argv: rl_zoo3.train's arguments (default: the command line's)
    :param prog: The program name in rl_zoo3's messages (default: the command line's)
    """
    command_line = sys.argv
    if argv is not None:
        sys.argv = [prog or sys.argv[0], *argv]
    zoo_algorithms()  # rl_zoo3's --algo offers the registered algorithms it lacks
    try:
        with experiment_manager(EquivariantExperimentManager), _zoo_parser():
            rl_zoo3.train.train()
    finally:
        sys.argv = command_line


if __name__ == "__main__":
    main()
