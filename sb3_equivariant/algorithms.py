"""
The algorithms the package works with, one entry each by rl_zoo3's name: the SB3 class (imported when it is first
needed, so that sb3-contrib's stay optional), the package's policy names for it, what the metrics measure and what
``export`` exports, its YAML file and whether it is on-policy. The policy names, the metrics, the export, the arms of a
comparison and the command line read these entries; adding an algorithm is adding an entry (and its policy classes).
"""

from __future__ import annotations

import difflib
import importlib
import sys
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from sb3_equivariant.errors import UserError

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

#: What the metrics can measure, and how a message names it
MEASURES = {
    "actions": "action distribution or deterministic actions",
    "values": "state values",
    "q_values": "Q-values",
    "quantiles": "Q-value quantiles",
    "q_vector": "Q-values of every action (or their quantiles), permuted with the actions",
}
#: The policy name every SB3 algorithm has of its own
PLAIN_POLICY = "MlpPolicy"
#: The formats ``export`` writes an actor in, and the suffix of each one's file
EXPORT_SUFFIXES = {"torchscript": ".pt", "onnx": ".onnx"}
EXPORT_FORMATS = tuple(EXPORT_SUFFIXES)

_ACTOR_CRITIC = {
    "EquivMlpPolicy": "sb3_equivariant.policies.actor_critic:EquivActorCriticPolicy",
    "RelaxedEquivMlpPolicy": "sb3_equivariant.policies.relaxed:RelaxedEquivActorCriticPolicy",
    "MirrorLossMlpPolicy": "sb3_equivariant.policies.mirror_loss:MirrorLossActorCriticPolicy",
    "EquivMultiInputPolicy": "sb3_equivariant.policies.actor_critic:EquivMultiInputActorCriticPolicy",
    "MirrorLossMultiInputPolicy": "sb3_equivariant.policies.mirror_loss:MirrorLossMultiInputActorCriticPolicy",
    "EquivCnnPolicy": "sb3_equivariant.policies.cnn:EquivActorCriticCnnPolicy",
}
_TD3 = {
    "EquivMlpPolicy": "sb3_equivariant.policies.off_policy:EquivTD3Policy",
    "RelaxedEquivMlpPolicy": "sb3_equivariant.policies.relaxed:RelaxedEquivTD3Policy",
    "EquivMultiInputPolicy": "sb3_equivariant.policies.off_policy:EquivMultiInputTD3Policy",
    "EquivCnnPolicy": "sb3_equivariant.policies.cnn:EquivCnnTD3Policy",
}
_SAC = {
    "EquivMlpPolicy": "sb3_equivariant.policies.off_policy:EquivSACPolicy",
    "RelaxedEquivMlpPolicy": "sb3_equivariant.policies.relaxed:RelaxedEquivSACPolicy",
    "MirrorLossMlpPolicy": "sb3_equivariant.policies.mirror_loss:MirrorLossSACPolicy",
    "EquivMultiInputPolicy": "sb3_equivariant.policies.off_policy:EquivMultiInputSACPolicy",
    "MirrorLossMultiInputPolicy": "sb3_equivariant.policies.mirror_loss:MirrorLossMultiInputSACPolicy",
    "EquivCnnPolicy": "sb3_equivariant.policies.cnn:EquivCnnSACPolicy",
}
_TQC = {
    "EquivMlpPolicy": "sb3_equivariant.policies.tqc:EquivTQCPolicy",
    "EquivMultiInputPolicy": "sb3_equivariant.policies.tqc:EquivMultiInputTQCPolicy",
}
_CROSSQ = {"EquivMlpPolicy": "sb3_equivariant.policies.crossq:EquivCrossQPolicy"}
_DQN = {
    "EquivMlpPolicy": "sb3_equivariant.policies.q_learning:EquivDQNPolicy",
    "EquivMultiInputPolicy": "sb3_equivariant.policies.q_learning:EquivMultiInputDQNPolicy",
    "EquivCnnPolicy": "sb3_equivariant.policies.cnn:EquivCnnDQNPolicy",
}
_QRDQN = {
    "EquivMlpPolicy": "sb3_equivariant.policies.qrdqn:EquivQRDQNPolicy",
    "EquivCnnPolicy": "sb3_equivariant.policies.qrdqn:EquivCnnQRDQNPolicy",
}
_TRPO = {"EquivMlpPolicy": _ACTOR_CRITIC["EquivMlpPolicy"], "RelaxedEquivMlpPolicy": _ACTOR_CRITIC["RelaxedEquivMlpPolicy"]}
_ARS = {
    "EquivMlpPolicy": "sb3_equivariant.policies.ars:EquivARSPolicy",
    "EquivLinearPolicy": "sb3_equivariant.policies.ars:EquivARSLinearPolicy",
}
_MASKABLE = {"EquivMlpPolicy": "sb3_equivariant.policies.maskable:EquivMaskableActorCriticPolicy"}
_RECURRENT = {
    "EquivMlpLstmPolicy": "sb3_equivariant.policies.recurrent:EquivRecurrentActorCriticPolicy",
    "MirrorLossMlpLstmPolicy": "sb3_equivariant.policies.recurrent_mirror_loss:MirrorLossRecurrentActorCriticPolicy",
}
_LSTM_SPELLINGS = {
    PLAIN_POLICY: "MlpLstmPolicy",
    "EquivMlpPolicy": "EquivMlpLstmPolicy",
    "MirrorLossMlpPolicy": "MirrorLossMlpLstmPolicy",
}


@dataclass(frozen=True)
class Algorithm:
    """
    One algorithm, as the package works with it.

    :param name: rl_zoo3's name (``ppo``)
    :param library: The package that defines its class (``stable_baselines3``, ``sb3_contrib``)
    :param class_name: Its class there (``PPO``)
    :param on_policy: Whether it learns from rollouts (a rollout buffer) rather than from a replay buffer
    :param policies: The package's policy names for it (added to the class's ``policy_aliases``), each with its
        class as ``module:Class``; ``MlpPolicy`` is the algorithm's own
    :param measures: What the metrics measure of its models, among ``MEASURES``: the policy's ``actions``, and
        ``values`` (V), ``q_values`` (each critic's Q) or ``quantiles`` (each critic's quantiles of Q); for a
        Q-learning algorithm, whose policy is the argmax of its Q-values, ``q_vector``
    :param exports: What ``export`` writes of its models: ``"actor"`` (the deterministic actor; a Q-learning
        algorithm's greedy policy), ``"recurrent"`` (one step of it, with its LSTM state as input and output), ``""``
        for nothing (yet)
    :param yaml: The package's rl-zoo YAML file for it (in ``sb3_equivariant/hyperparams``), if it has one
    :param unsupported: Why it measures or exports nothing (yet), for the messages
    :param spellings: Its own names of the arms' policy names, where they differ (RecurrentPPO's plain policy is
        ``MlpLstmPolicy``, and its equivariant one ``EquivMlpLstmPolicy``)
    :param augmented_buffer: The symmetric buffer the ``augmented`` arm trains through, as a dotted class path (``None``:
        ``SymmetricRolloutBuffer`` on-policy, ``SymmetricReplayBuffer`` off-policy; see ``symmetric_buffer``); ``""``
        for an algorithm that learns from no buffer (ARS), which has no ``augmented`` arm
    """

    name: str
    library: str
    class_name: str
    on_policy: bool
    policies: dict[str, str] = field(default_factory=dict)
    measures: tuple[str, ...] = ()
    exports: str = ""
    yaml: str | None = None
    unsupported: str = ""
    spellings: dict[str, str] = field(default_factory=dict)
    augmented_buffer: str | None = None

    def algorithm_class(self) -> type[BaseAlgorithm]:
        """The SB3 class, imported now (``UserError`` naming the package if it is not installed)."""
        try:
            module = importlib.import_module(self.library)
        except ImportError:
            raise UserError(
                f"algorithm {self.name}: its class {self.class_name} is in {self.library}, which is not installed"
            ) from None
        return getattr(module, self.class_name)

    def policy_classes(self) -> dict[str, type]:
        """The package's policies of the algorithm by name, imported now."""
        classes = {}
        for alias, path in self.policies.items():
            module, _, name = path.partition(":")
            classes[alias] = getattr(importlib.import_module(module), name)
        return classes

    def spelt(self, policy: str) -> str:
        """The algorithm's own name of a policy name (``MlpPolicy`` is RecurrentPPO's ``MlpLstmPolicy``)."""
        return self.spellings.get(policy, policy)

    def takes(self, policy: str) -> bool:
        """Whether the algorithm has a policy of this name (its own ``MlpPolicy`` or one of ``policies``)."""
        spelt = self.spelt(policy)
        return spelt == self.spelt(PLAIN_POLICY) or spelt in self.policies

    def require(self, *measures: str) -> None:
        """
        ``UserError`` unless the metrics measure one of ``measures`` of the algorithm's models.

        :param measures: Among ``MEASURES``
        """
        if any(m in self.measures for m in measures):
            return
        if not self.measures:
            raise UserError(f"algorithm {self.name}: measuring equivariance is not supported yet ({self.unsupported})")
        raise UserError(
            f"algorithm {self.name}: its models have no {MEASURES[measures[0]]} to measure; the metrics measure its "
            + " and ".join(MEASURES[m] for m in self.measures)
        )

    def require_export(self) -> None:
        """``UserError`` unless ``export`` writes the algorithm's actor."""
        if not self.exports:
            raise UserError(f"algorithm {self.name}: exporting its actor is not supported yet ({self.unsupported})")

    @property
    def symmetric_buffer(self) -> str:
        """The dotted class path of the buffer the ``augmented`` arm trains through."""
        if self.augmented_buffer is not None:
            return self.augmented_buffer
        return f"sb3_equivariant.buffers.{'SymmetricRolloutBuffer' if self.on_policy else 'SymmetricReplayBuffer'}"

    @property
    def has_buffer(self) -> bool:
        """Whether it learns from a rollout or replay buffer (ARS evaluates whole episodes and keeps none)."""
        return self.augmented_buffer != ""

    @property
    def buffer_option(self) -> str:
        """The constructor argument that sets its buffer class: ``rollout_buffer_class`` or ``replay_buffer_class``."""
        return "rollout_buffer_class" if self.on_policy else "replay_buffer_class"


def _entries(*algorithms: Algorithm) -> dict[str, Algorithm]:
    return {a.name: a for a in algorithms}


_SB3, _CONTRIB = "stable_baselines3", "sb3_contrib"
_V, _Q = ("actions", "values"), ("actions", "q_values")

#: The registered algorithms by rl_zoo3's name, in the order messages list them (DDPG shares TD3's
#: ``policy_aliases`` dictionary, and so its policies)
ALGORITHMS: dict[str, Algorithm] = _entries(
    Algorithm("ppo", _SB3, "PPO", on_policy=True, policies=_ACTOR_CRITIC, measures=_V, exports="actor", yaml="ppo.yml"),
    Algorithm("a2c", _SB3, "A2C", on_policy=True, policies=_ACTOR_CRITIC, measures=_V, exports="actor", yaml="a2c.yml"),
    Algorithm("sac", _SB3, "SAC", on_policy=False, policies=_SAC, measures=_Q, exports="actor", yaml="sac.yml"),
    Algorithm("td3", _SB3, "TD3", on_policy=False, policies=_TD3, measures=_Q, exports="actor", yaml="td3.yml"),
    Algorithm("ddpg", _SB3, "DDPG", on_policy=False, policies=_TD3, measures=_Q, exports="actor"),
    Algorithm("tqc", _CONTRIB, "TQC", on_policy=False, policies=_TQC, measures=("actions", "quantiles"), exports="actor",
              yaml="tqc.yml"),
    Algorithm("crossq", _CONTRIB, "CrossQ", on_policy=False, policies=_CROSSQ, measures=_Q, exports="actor",
              yaml="crossq.yml"),
    Algorithm("dqn", _SB3, "DQN", on_policy=False, policies=_DQN, measures=("q_vector",), exports="actor",
              yaml="dqn.yml"),
    Algorithm("qrdqn", _CONTRIB, "QRDQN", on_policy=False, policies=_QRDQN, measures=("q_vector",), exports="actor",
              yaml="qrdqn.yml"),
    Algorithm("trpo", _CONTRIB, "TRPO", on_policy=True, policies=_TRPO, measures=_V, exports="actor", yaml="trpo.yml"),
    Algorithm("ars", _CONTRIB, "ARS", on_policy=False, policies=_ARS, measures=("actions",), exports="actor",
              yaml="ars.yml", augmented_buffer=""),
    Algorithm("ppo_lstm", _CONTRIB, "RecurrentPPO", on_policy=True, policies=_RECURRENT, measures=_V,
              exports="recurrent", yaml="ppo_lstm.yml", spellings=_LSTM_SPELLINGS,
              augmented_buffer="sb3_equivariant.recurrent_buffer.SymmetricRecurrentRolloutBuffer"),
    Algorithm("ppo_mask", _CONTRIB, "MaskablePPO", on_policy=True, policies=_MASKABLE, measures=_V, yaml="ppo_mask.yml",
              unsupported="the greedy masked actor needs the action mask as a second input, which the exported graph "
                          "does not take; export the unmasked logits' policy with PPO, or apply the mask to the logits "
                          "of the model's policy in Python",
              augmented_buffer="sb3_equivariant.maskable_buffer.SymmetricMaskableRolloutBuffer"),
)  # fmt: skip


def get_algorithm(name: str) -> Algorithm:
    """
    The registered algorithm of an rl_zoo3 name.

    :param name: rl_zoo3's name (``ppo``, ``sac``, ...)
    :raises UserError: for a name not registered, with the closest registered one
    """
    if name in ALGORITHMS:
        return ALGORITHMS[name]
    close = difflib.get_close_matches(str(name), list(ALGORITHMS), n=1)
    hint = f"; did you mean {close[0]}?" if close else ";"
    raise UserError(f"unknown algorithm {name!r}{hint} The package knows {', '.join(ALGORITHMS)}")


def exported_algorithms() -> list[str]:
    """The registered algorithms whose actors ``export`` writes, by rl_zoo3's name."""
    return [a.name for a in ALGORITHMS.values() if a.exports]


def algorithm_of(model: BaseAlgorithm) -> Algorithm:
    """
    The registered algorithm of a model: the entry of the nearest class in its class's hierarchy (a subclass of PPO
    is PPO; DDPG, a subclass of TD3, is DDPG). Only the libraries already imported are looked in.

    :param model: An SB3 model
    :raises UserError: for a model of an algorithm not registered
    """
    classes = {}
    for algorithm in ALGORITHMS.values():
        if algorithm.library in sys.modules:  # a model of a library not imported is not one of its classes
            classes[algorithm.algorithm_class()] = algorithm
    for cls in type(model).__mro__:
        if cls in classes:
            return classes[cls]
    raise UserError(
        f"{type(model).__name__} is not a registered algorithm (registered: {', '.join(ALGORITHMS)}); add it with "
        "sb3_equivariant.algorithms.register_algorithm"
    )


def policies_being_imported(library: str) -> bool:
    """
    Whether a module of the policies of an algorithm of ``library``, or a package of it below the top one, is being
    imported (and so imports the library): its classes are not all defined yet, and that module registers them when it
    has run (``sb3_equivariant.policies``, ``sb3_equivariant.policies.tqc``, ... call ``register_policies``).

    :param library: ``stable_baselines3``, ``sb3_contrib``, ...
    """
    names = set()
    for algorithm in ALGORITHMS.values():
        for path in algorithm.policies.values() if algorithm.library == library else ():
            parts = path.partition(":")[0].split(".")
            names |= {".".join(parts[:i]) for i in range(2, len(parts) + 1)}
    modules = (sys.modules.get(name) for name in names)
    return any(getattr(getattr(m, "__spec__", None), "_initializing", False) for m in modules)


def register_policies(library: str) -> None:
    """
    Add the package's policy names of every registered algorithm of ``library`` to its class's ``policy_aliases``
    (this imports the library and the policies).

    :param library: ``stable_baselines3``, ``sb3_contrib``, ...
    """
    for algorithm in ALGORITHMS.values():
        if algorithm.library == library and algorithm.policies:
            algorithm.algorithm_class().policy_aliases.update(algorithm.policy_classes())


def register_algorithm(algorithm: Algorithm, overwrite: bool = False) -> None:
    """
    Register an algorithm and its policy names (this imports its library and policies).

    :param algorithm: The entry
    :param overwrite: Replace an entry of the same name instead of raising
    """
    if algorithm.name in ALGORITHMS and not overwrite:
        raise ValueError(f"an algorithm is already registered as {algorithm.name!r}; pass overwrite=True to replace it")
    unknown = [m for m in algorithm.measures if m not in MEASURES]
    if unknown:
        raise ValueError(f"algorithm {algorithm.name}: unknown measures {unknown}; choose among {', '.join(MEASURES)}")
    ALGORITHMS[algorithm.name] = algorithm
    algorithm.algorithm_class().policy_aliases.update(algorithm.policy_classes())


def libraries() -> list[str]:
    """The libraries of the registered algorithms, in the registry's order."""
    return list(dict.fromkeys(a.library for a in ALGORITHMS.values()))


def yaml_algorithms() -> list[str]:
    """The registered algorithms the package has a YAML file for, by name."""
    return sorted(a.name for a in ALGORITHMS.values() if a.yaml)
