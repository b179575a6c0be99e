"""The optional parts of the package (``pip install "sb3-equivariant[EXTRA]"``) and a check that names the missing one."""

from __future__ import annotations

import contextlib
import functools
import importlib
import importlib.util
import io
import re
from typing import NoReturn

import gymnasium as gym
from gymnasium.error import DependencyNotInstalled

from sb3_equivariant.errors import UserError

#: The module each extra provides, by extra
EXTRAS = {
    "zoo": ("rl_zoo3",),  # training engine: rl_zoo3 train, enjoy, optimize
    "plots": ("scipy", "matplotlib"),  # statistics over seeds and figures of compare, generalize, dt-compare
    "offline": ("minari", "h5py"),  # Minari datasets and the Decision Transformer commands
    "box2d": ("Box2D", "pygame"),  # LunarLander
    "export": ("onnx", "onnxruntime"),  # ONNX export of actors, and checking it
    "ray": ("ray",),  # runs of compare, generalize and dt-compare as tasks on a Ray cluster (--ray)
    "robotics": ("gymnasium_robotics",),  # gymnasium-robotics' goal tasks (PointMaze) and their groups
    "minigrid": ("minigrid",),  # MiniGrid's grid worlds (image observations) and the mirror of their view
}
#: What each command needs
COMMANDS = {
    "train": ("zoo",),
    "compare": ("zoo", "plots"),
    "generalize": ("zoo", "plots"),
    "collect": ("zoo", "offline"),
    "dt-train": ("offline",),
    "dt-eval": ("offline",),
    "dt-compare": ("offline", "plots"),
    "export": (),  # ONNX needs the export extra: said when --format onnx is asked for
}


class MissingExtra(UserError):
    """An optional dependency of a command is not installed."""


def missing_extras(*extras: str) -> list[str]:
    """The extras among ``extras`` of which a module cannot be imported."""
    return [extra for extra in extras if any(importlib.util.find_spec(module) is None for module in EXTRAS[extra])]


def require_extras(what: str, *extras: str) -> None:
    """
    ``MissingExtra`` naming the ``pip install`` that gives ``what`` the extras it needs.

    :param what: What needs them (a command, an env)
    :param extras: Names of ``EXTRAS``
    """
    missing = missing_extras(*extras)
    if missing:
        modules = [module for extra in missing for module in EXTRAS[extra]]
        raise MissingExtra(
            f"{what} needs {', '.join(m for m in modules if importlib.util.find_spec(m) is None)}: "
            f'pip install "sb3-equivariant[{",".join(missing)}]"'
        )


#: The extras some of gymnasium's envs need, by the module their entry points are in
ENV_EXTRAS = {"gymnasium.envs.box2d": "box2d"}  # LunarLander, BipedalWalker, CarRacing


class MissingEnvExtra(MissingExtra, DependencyNotInstalled):
    """An env needs an extra that is not installed (also gymnasium's ``DependencyNotInstalled``)."""


def name_env_extras() -> None:
    """
    Point gymnasium's envs whose extra is missing at it: making one (``gym.make``, or an SB3 algorithm given the env
    id) raises ``MissingEnvExtra`` with the ``pip install "sb3-equivariant[EXTRA]"`` that gives it, instead of
    gymnasium's advice to build the package from source (swig). Envs whose extra is installed are left alone.
    """
    missing = {prefix: extra for prefix, extra in ENV_EXTRAS.items() if missing_extras(extra)}
    if not missing:
        return
    for spec in gym.registry.values():
        entry = spec.entry_point
        extra = next((e for p, e in missing.items() if isinstance(entry, str) and entry.startswith(p + ".")), None)
        if extra is not None:
            spec.entry_point = functools.partial(_needs_extra, spec.id, extra)


def _needs_extra(env_id: str, extra: str, **kwargs: object) -> NoReturn:
    """The entry point of an env whose extra is missing."""
    try:
        require_extras(env_id, extra)
    except MissingExtra as error:
        raise MissingEnvExtra(str(error)) from None
    raise MissingEnvExtra(f'{env_id} needs the {extra} extra: pip install "sb3-equivariant[{extra}]"')


#: Packages that register envs, by a pattern of the ids they register, with their extra
ENV_PACKAGES = {
    "gymnasium_robotics": (re.compile(r"(Point|Ant)Maze_.+-v[0-9]+"), "robotics"),
    "minigrid": (re.compile(r"MiniGrid-.+-v[0-9]+"), "minigrid"),
}


def import_env_package(package: str) -> None:
    """
    Import a package that registers envs, without the notice gymnasium-robotics 1.4 prints at its import (about its
    Adroit tasks' rewards, none of which the package uses), so that a command's error stays one line.

    :param package: The package
    """
    with contextlib.redirect_stderr(io.StringIO()):
        importlib.import_module(package)


def env_packages(env_id: str) -> list[str]:
    """
    The packages rl_zoo3 must import (``--gym-packages``) for an env id: this one, and the package registering the env
    if another does (gymnasium-robotics' mazes); ``UserError`` naming the extra when that package is not installed.

    :param env_id: The env id
    """
    packages = ["sb3_equivariant"]
    for package, (pattern, extra) in ENV_PACKAGES.items():
        if pattern.fullmatch(env_id):
            if importlib.util.find_spec(package) is None:
                raise UserError(f'{env_id} is a {package} env: pip install "sb3-equivariant[{extra}]"')
            packages.append(package)
    return packages
