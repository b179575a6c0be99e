"""
The data that moves between the runner, the commands and the reports, as typed records: what a run's result holds
(``RunResult``, and ``FinishedRun`` once checked, as in ``result.json``) and what a results folder's ``settings.json``
holds (``Settings``). Both are stored as JSON, so they are ``TypedDict``: plain dicts at run time, checked by mypy.
"""

from __future__ import annotations

from typing import TypedDict

from sb3_equivariant.groups.symmetry import GroupRecord


class _Evaluations(TypedDict):
    arm: str
    seed: int
    eval_timesteps: list[int]
    eval_returns: list[float]


class RunResult(_Evaluations, total=False):
    """
    One run's result: its deterministic evaluations (every run has them) and what its kind of run adds.

    :param timesteps: Timesteps trained (rl_zoo3 runs)
    :param eval_successes: The evaluations' success rates, for an env that says whether an episode succeeded
    :param episodes: Training episodes' logs as columns (``timestep``, ``cumulative_return``, ...)
    :param equivariance: The equivariance callback's log as columns (``timestep``, ``policy``, ``value`` or ``q``, ...)
    :param trained_side: Mean return on the trained side (``generalize``)
    :param mirrored_side: Mean return on the mirrored side (``generalize``)
    :param eval_normalized_scores: Minari's normalised scores of the evaluations (``dt-compare``)
    :param losses: Mean training loss before each evaluation (``dt-compare``)
    """

    timesteps: int
    eval_successes: list[float]
    episodes: dict[str, list[float]]
    equivariance: dict[str, list[float]]
    trained_side: float
    mirrored_side: float
    eval_normalized_scores: list[float | None]
    losses: list[float]


class FinishedRun(RunResult):
    """
    A run's record once the runner has checked its output (``result.json``): its result, and

    :param status: ``"finished"``
    :param wall_time: Seconds from the run's start to its check (runs sharing the machine with ``--jobs`` others)
    :param made_with: What the run was made with (``runs.made_with``): its budget, evaluation settings and a digest
        of the folder's settings that it depends on
    """

    status: str
    wall_time: float
    made_with: dict


class ArmSettings(TypedDict, total=False):
    """
    One arm's settings in a results folder.

    :param changes: What the arm changes in the rl_zoo3 YAML entry (rl_zoo3 comparisons)
    :param group: The record of the group the arm's policy is equivariant to (``None`` for a plain arm)
    """

    changes: dict[str, str]
    group: GroupRecord | None


class _SettingsBase(TypedDict):
    command: str
    version: str
    arms: dict[str, ArmSettings]


class Settings(_SettingsBase, total=False):
    """
    What a results folder's runs were made with: the command, the package version, every arm's settings, and what the
    command shares among its runs. Every later command on the folder must have the same, but may add arms.

    :param algo: rl_zoo3 algorithm (``compare``, ``generalize``)
    :param env: Env id
    :param timesteps: Budget per run (rl_zoo3 runs)
    :param eval_freq: Timesteps between evaluations
    :param eval_episodes: Episodes per evaluation (``generalize``: of the final evaluation on each side)
    :param threshold: Return for timesteps to threshold (``compare``)
    :param coordinate: The coordinate that decides the side (``generalize``)
    :param hyperparams: The user's ``--hyperparams``, unevaluated
    :param yaml_entry: The env's YAML entry with them
    :param group: The record of the env's registered group, if any
    :param dataset: Minari dataset id (``dt-compare``)
    :param dataset_size: Its ``episodes`` and ``steps``
    :param dataset_digest: A SHA-256 of its episodes (states, actions, rewards)
    :param steps: Gradient steps per run (``dt-compare``)
    :param dt_settings: The Decision Transformer's training settings
    """

    algo: str
    env: str
    timesteps: int
    eval_freq: int
    eval_episodes: int
    threshold: float | None
    coordinate: int | None
    hyperparams: dict[str, str]
    yaml_entry: dict
    group: GroupRecord | None
    dataset: str
    dataset_size: dict[str, int]
    dataset_digest: str
    steps: int
    dt_settings: dict
