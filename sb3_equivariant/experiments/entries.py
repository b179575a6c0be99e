"""
rl_zoo3's YAML files as a comparison reads them: the package's file per algorithm, one env's entry, the user's
``--hyperparams`` overrides applied to it, and the threshold its callbacks configure.
"""

from __future__ import annotations

import ast
import difflib
import inspect
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym
import yaml

from sb3_equivariant.algorithms import ALGORITHMS, yaml_algorithms
from sb3_equivariant.errors import UserError
from sb3_equivariant.extras import MissingExtra, env_packages, import_env_package
from sb3_equivariant.files import package_file

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

#: The keys of an entry that rl_zoo3 reads itself; every other key is an argument of the algorithm's constructor
ZOO_KEYS = frozenset(
    {"n_timesteps", "n_envs", "policy", "normalize", "monitor_kwargs", "env_kwargs", "frame_stack", "env_wrapper",
     "vec_env_wrapper", "callback", "noise_type", "noise_std"}
)  # fmt: skip
#: The constructor arguments rl_zoo3 gives itself, from its own options
ZOO_ARGUMENTS = frozenset({"env", "tensorboard_log", "seed", "verbose", "device"})


def default_conf(algo: str) -> Path:
    """
    The package's YAML file for an algorithm, as its entry in ``sb3_equivariant.algorithms`` names it (``UserError``
    naming those there are if it has none: an algorithm rl_zoo3 has and the package does not register needs a file).
    """
    algorithm = ALGORITHMS.get(algo)
    if algorithm is None or algorithm.yaml is None:
        known = ", ".join(yaml_algorithms())
        raise UserError(f"the package has no YAML file for {algo!r} (it has {known}); pass one with --conf")
    return package_file(algorithm.yaml)


def check_env(env_id: str) -> None:
    """
    ``UserError`` for an env that gymnasium cannot make here: unknown, or a dependency missing (Box2D). The envs rl_zoo3
    registers (its velocity-masked ``NoVel`` envs, ...) are known, as in its training, and so are those of the packages
    its training imports for the env (``env_packages``: gymnasium-robotics' mazes).
    """
    import rl_zoo3.import_envs  # noqa: F401

    for package in env_packages(env_id):
        import_env_package(package)
    try:
        gym.make(env_id).close()
    except MissingExtra:  # an env of the package's extras: the message names it
        raise
    except gym.error.DependencyNotInstalled as error:
        raise MissingExtra(
            f'{env_id} needs a package that is not installed ({error}); for Box2D envs: pip install "sb3-equivariant[box2d]"'
        ) from None
    except gym.error.Error as error:
        raise UserError(f"gymnasium cannot make {env_id!r}: {error}") from None


def read_yaml(conf: Path | str, kind: str = "an rl-zoo") -> dict:
    """
    The entries of an rl-zoo YAML file (or of another file of entries by env id), by env id.

    :param conf: The YAML file
    :param kind: What the file should be, for the messages (``"a DT"``: the Decision Transformer's)
    :raises UserError: for a file that is missing, unreadable, not YAML or not a mapping
    """
    conf = Path(conf)
    if not conf.is_file():
        raise UserError(f"no YAML file {conf}")
    try:
        entries = yaml.safe_load(conf.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise UserError(f"{conf} is not a readable YAML file: {' '.join(str(error).split())}") from None
    if entries is None:
        return {}
    if not isinstance(entries, dict):
        raise UserError(f"{conf} is not {kind} YAML file: it must map env ids to their settings")
    return entries


#: The names rl_zoo3 reads as a YAML file of hyperparameters: any other it imports as a Python module
ZOO_YAML_SUFFIXES = (".yml", ".yaml")


def check_zoo_yaml_name(conf: Path | str, option: str) -> None:
    """``UserError`` for a YAML file that rl_zoo3 would import as a Python module: its name must end in .yml or .yaml."""
    if not str(conf).endswith(ZOO_YAML_SUFFIXES):
        raise UserError(
            f"{option} {conf}: rl_zoo3 reads a hyperparameter file as YAML only if its name ends in .yml or .yaml "
            "(it imports any other as a Python module); rename the file"
        )


def no_entry(conf: Path | str, env_id: str, entries: dict) -> UserError:
    """The error for a file of ``entries`` by env id that has none for ``env_id``, naming those it has."""
    return UserError(f"{conf} has no entry for {env_id}; it has {', '.join(map(str, entries)) or 'none'}")


def yaml_entry(conf: Path, env_id: str, kind: str = "an rl-zoo") -> dict:
    """
    One env's entry of an rl-zoo YAML file (or of another file of entries by env id).

    :param conf: The YAML file
    :param env_id: The env id
    :param kind: What the file should be, for the messages (see ``read_yaml``)
    :raises UserError: as ``read_yaml``, and for an env without an entry or an entry that is not a mapping
    """
    entries = read_yaml(conf, kind)
    if env_id not in entries:
        raise no_entry(conf, env_id, entries)
    if not isinstance(entries[env_id], dict):
        raise UserError(f"{conf}'s entry for {env_id} is not a mapping of settings to values")
    return entries[env_id]


def zoo_algorithms() -> dict[str, type[BaseAlgorithm]]:
    """
    rl_zoo3's algorithms by name (its ``ALGOS``, which its ``train`` offers as ``--algo``), with every registered
    algorithm it lacks added to them in place (sb3-contrib's MaskablePPO as ``ppo_mask``).
    """
    from rl_zoo3.utils import ALGOS

    for name, algorithm in ALGORITHMS.items():
        if name not in ALGOS:
            try:
                ALGOS[name] = algorithm.algorithm_class()
            except UserError:  # its library is not installed
                continue
    return ALGOS


def algorithm_class(algo: str) -> type[BaseAlgorithm]:
    """
    rl_zoo3's class of an algorithm name (see ``zoo_algorithms``).

    :raises UserError: for a name rl_zoo3 does not know
    """
    ALGOS = zoo_algorithms()
    if algo not in ALGOS:
        raise UserError(f"rl_zoo3 has no algorithm {algo!r}; choose among {', '.join(ALGOS)}")
    return ALGOS[algo]


def check_keys(algo: str, settings: dict, where: str) -> None:
    """
    ``UserError`` for a setting that neither rl_zoo3 nor the algorithm's constructor takes (a misspelt key, with the
    closest one suggested) or that rl_zoo3 sets itself (``seed``, ``device``, ...).

    :param algo: rl_zoo3 algorithm name
    :param settings: An entry, or the ``--hyperparams`` overrides
    :param where: Where the settings come from, for the message
    """
    cls = algorithm_class(algo)
    parameters = inspect.signature(cls).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return
    known = sorted((set(parameters) - ZOO_ARGUMENTS) | ZOO_KEYS | set(installed_buffer_keys(algo)))
    for key in settings:
        if key in ZOO_ARGUMENTS:
            raise UserError(f"{where}: {key} is set by rl_zoo3 from its own options (--seed, --device, ...), not a setting")
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f"; did you mean {close[0]}?" if close else f" (it takes {', '.join(known)})"
            raise UserError(f"{where}: {key} is not a setting of {cls.__name__}{hint}")


def installed_buffer_keys(algo: str) -> tuple[str, ...]:
    """
    The buffer settings ``sb3-equivariant train`` takes for an on-policy algorithm whose constructor has none
    (RecurrentPPO: it installs the buffer once the model is built, ``recurrent_buffer.install_rollout_buffer``).

    :param algo: rl_zoo3 algorithm name
    """
    algorithm = ALGORITHMS.get(algo)
    if algorithm is None or not algorithm.on_policy:
        return ()
    if "rollout_buffer_class" in inspect.signature(algorithm_class(algo)).parameters:
        return ()
    return ("rollout_buffer_class", "rollout_buffer_kwargs")


def require_budget(entry: dict, where: str, option: str) -> None:
    """``UserError`` for an entry without ``n_timesteps``, which rl_zoo3 needs in every entry (``option`` overrides it)."""
    if "n_timesteps" not in entry:
        raise UserError(
            f"{where} has no n_timesteps, which rl_zoo3 needs in every entry ({option} overrides its value): add "
            "n_timesteps: N to the entry"
        )


def yaml_threshold(entry: dict) -> float | None:
    """The ``CumulativeReturnCallback`` threshold configured in a YAML entry, if any."""
    callbacks = entry.get("callback") or []
    for callback in callbacks if isinstance(callbacks, list) else [callbacks]:
        if isinstance(callback, dict):
            for name, kwargs in callback.items():
                if name.endswith("CumulativeReturnCallback") and kwargs:
                    return kwargs.get("threshold")
    return None


def parse_hyperparams(hyperparams: Sequence[str] | None) -> dict[str, str]:
    """rl_zoo3's ``--hyperparams key:value ...`` as a dict of the (unevaluated) values."""
    pairs = [text.partition(":") for text in hyperparams or []]
    bad = [key + sep + value for key, sep, value in pairs if not sep or not key]
    if bad:
        raise UserError(f"hyperparams must be key:value (as rl_zoo3's --hyperparams), not {', '.join(bad)}")
    for key, _, value in pairs:  # rl_zoo3 evaluates each value: one that does not parse fails every run
        try:
            compile(value, "--hyperparams", "eval")
        except SyntaxError as error:
            raise UserError(f"hyperparams {key}:{value}: {value!r} is not a Python expression ({error.msg})") from None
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
