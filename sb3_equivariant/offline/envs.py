"""
The envs of the offline commands. An env id read from a file (a checkpoint, a dataset's metadata) is made only if
gymnasium has registered it and it has no module part: gymnasium imports the ``MODULE`` of ``MODULE:ID``, so a file
could run code. An env the user names on the command line may have one: the user chose the module.
"""

from __future__ import annotations

import gymnasium as gym

from sb3_equivariant.errors import UserError

#: What a refusal of a file's env tells the user to do
ON_THE_COMMAND_LINE = "pass the env on the command line (--env ID, or --env MODULE:ID to import a module you trust)"


def registered_env_id(env_id: object, source: str) -> str:
    """
    An env id read from a file, checked to be a registered gymnasium id without a module part; ``UserError`` naming
    the file otherwise.

    :param env_id: The id the file holds
    :param source: The file, as the message names it
    """
    if not isinstance(env_id, str):
        reason = "which is not an env id"
    elif ":" in env_id:
        reason = "which has a module part (for MODULE:ID, gymnasium imports MODULE)"
    elif env_id not in gym.registry:
        reason = "which gymnasium has not registered here"
    else:
        return env_id
    raise UserError(
        f"{source} names the env {env_id!r}, {reason}; an env read from a file must be a registered gymnasium id "
        f"without a module part: {ON_THE_COMMAND_LINE}"
    )


def user_env(env: str) -> gym.Env:
    """
    The env a user named on the command line (``MODULE:ID`` imports ``MODULE``); ``UserError`` if gymnasium cannot
    make it.

    :param env: Gymnasium id
    """
    try:
        return gym.make(env)
    except (gym.error.Error, ModuleNotFoundError) as error:
        raise UserError(f"gymnasium cannot make {env!r}: {' '.join(str(error).split())}") from None


def spec_id(env: gym.Env) -> str:
    """The registered id of a made env (``MODULE:ID`` made gives ``ID``)."""
    assert env.spec is not None, "gym.make gives every env its spec"
    return env.spec.id


def dataset_env(data, name: str, env: str | None = None) -> gym.Env:
    """
    The evaluation env of a Minari dataset: ``env`` if the user named one, else the registered env of the id its
    metadata records (gymnasium's entry point, not the file's), with the recorded keyword arguments.

    :param data: The ``MinariDataset``
    :param name: Its id, for messages
    :param env: The env named on the command line, if any
    """
    if env is not None:
        return user_env(env)
    spec = getattr(data, "_eval_env_spec", None) or data.env_spec
    source = f"the Minari dataset {name!r}"
    if spec is None:
        raise UserError(f"{source} records no env: {ON_THE_COMMAND_LINE}")
    env_id = registered_env_id(spec.id, source)
    if spec.additional_wrappers:
        wrappers = ", ".join(repr(w.entry_point) for w in spec.additional_wrappers)
        raise UserError(
            f"{source} wraps its env {env_id} in {wrappers}: wrappers a file names are not imported; {ON_THE_COMMAND_LINE}"
        )
    return gym.make(env_id, **dict(spec.kwargs or {}))
