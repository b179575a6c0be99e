"""The optional parts of the package (``pip install "sb3-equivariant[EXTRA]"``) and a check that names the missing one."""

from __future__ import annotations

import importlib.util

from sb3_equivariant.errors import UserError

#: The module each extra provides, by extra
EXTRAS = {
    "zoo": ("rl_zoo3",),  # training engine: rl_zoo3 train, enjoy, optimize
    "plots": ("scipy", "matplotlib"),  # statistics over seeds and figures of compare, generalize, dt-compare
    "offline": ("minari", "h5py"),  # Minari datasets and the Decision Transformer commands
    "box2d": ("Box2D", "pygame"),  # LunarLander
    "export": ("onnx", "onnxruntime"),  # ONNX export of actors, and checking it
    "ray": ("ray",),  # runs of compare, generalize and dt-compare as tasks on a Ray cluster (--ray)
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
