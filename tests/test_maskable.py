"""
MaskablePPO's EquivMlpPolicy: masked action distributions permute with the actions for any mask permuted with them,
at random weights, after learning and after loading; the maze whose masks commute with its mirror, a mask that does
not named by the check, and the augmented arm's mirrored masks.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from sb3_contrib import MaskablePPO
from stable_baselines3.common.env_util import make_vec_env

import sb3_equivariant  # noqa: F401  (registers the policy names, MirrorMaze-v0 and its group)
from sb3_equivariant.algorithms import algorithm_of
from sb3_equivariant.callbacks import CumulativeReturnCallback
from sb3_equivariant.envs import ENV_ID, MirrorMaze
from sb3_equivariant.errors import UserError
from sb3_equivariant.experiments.arms import arm_changes
from sb3_equivariant.export import export_actor
from sb3_equivariant.groups import check_symmetry, find_group
from sb3_equivariant.maskable_buffer import SymmetricMaskableRolloutBuffer
from sb3_equivariant.metrics import policy_equivariance_error, value_invariance_error
from sb3_equivariant.policies.maskable import EquivMaskableActorCriticPolicy

GROUP = find_group(ENV_ID)
N = 64


def make(policy: str = "EquivMlpPolicy", **kwargs) -> MaskablePPO:
    return MaskablePPO(
        policy, ENV_ID, n_steps=64, batch_size=64, n_epochs=2, policy_kwargs={"net_arch": [16]}, seed=0, **kwargs
    )


def random_inputs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random observations (not only one-hot cells) and random masks, each with at least one valid action."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(N, GROUP.obs_dim)).astype(np.float32)
    masks = rng.random((N, GROUP.action_dim)) < 0.5
    masks[np.arange(N), rng.integers(GROUP.action_dim, size=N)] = True
    return obs, masks


def masked_error(model: MaskablePPO, seed: int = 0) -> tuple[float, float]:
    """Largest |pi(. | F s, P m) - P pi(. | s, m)| and |V(F s) - V(s)| over random states and masks."""
    obs, masks = random_inputs(seed)
    policy = model.policy
    action = th.tensor(np.array(GROUP.action.matrices[1]), dtype=th.float32)
    with th.no_grad():
        tensor = policy.obs_to_tensor(obs)[0]
        probs = policy.get_distribution(tensor, masks).distribution.probs.clone()
        mirrored = policy.obs_to_tensor(GROUP.transform_obs(1, obs))[0]
        probs_g = policy.get_distribution(mirrored, GROUP.transform_mask(1, masks)).distribution.probs
        values, values_g = policy.predict_values(tensor), policy.predict_values(mirrored)
    return float((probs_g - probs @ action.T).abs().max()), float((values_g - values).abs().max())


def test_masked_distributions_permute_with_the_actions_at_random_weights_after_learning_and_loading(tmp_path):
    model = make()
    assert isinstance(model.policy, EquivMaskableActorCriticPolicy)
    assert max(masked_error(model)) < 1e-6
    model.learn(256)
    assert max(masked_error(model, seed=1)) < 1e-6
    model.save(tmp_path / "model.zip")
    loaded = MaskablePPO.load(tmp_path / "model.zip", device="cpu")
    assert max(masked_error(loaded, seed=2)) < 1e-6
    obs, masks = random_inputs(3)
    actions, _ = model.predict(obs, action_masks=masks, deterministic=True)
    assert masks[np.arange(N), actions].all()  # the greedy masked action is a valid one
    mirrored, _ = loaded.predict(GROUP.transform_obs(1, obs), action_masks=GROUP.transform_mask(1, masks), deterministic=True)
    assert (mirrored == GROUP.transform_action(1, actions)).all()


def test_the_plain_policy_is_not_equivariant():
    probs_error, value_error = masked_error(make("MlpPolicy"))
    assert probs_error > 1e-3 and value_error > 1e-3


def test_the_metrics_measure_maskable_models():
    obs, _ = random_inputs()
    assert algorithm_of(make()).name == "ppo_mask"
    assert policy_equivariance_error(make(), obs) < 1e-6 and value_invariance_error(make(), obs) < 1e-6
    plain = make("MlpPolicy")
    assert policy_equivariance_error(plain, obs) > 1e-4 and value_invariance_error(plain, obs) > 1e-4


def test_the_maze_and_its_masks_are_symmetric():
    report = check_symmetry(ENV_ID, n_states=100)
    assert report.verdict == "exact" and report.mask_mismatches == 0, report
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    assert env.unwrapped.action_masks().tolist() == [True, False, True, True]  # the wall above the start


class _LopsidedMaze(MirrorMaze):
    """The maze with moving right masked in the leftmost column, where its mirror image (left) is not masked."""

    def action_masks(self) -> np.ndarray:
        masks = super().action_masks()
        masks[3] &= self._cell()[0] != 0
        return masks


def test_masks_that_do_not_commute_are_reported_with_the_actions():
    report = check_symmetry(gym.wrappers.TimeLimit(_LopsidedMaze(), 100), ENV_ID, n_states=100)
    assert report.verdict == "broken" and report.mask_mismatches > 0
    assert report.mask_actions == (2, 3)  # right masked at the left wall, left not masked at the right wall
    assert "image action" in report.reason and "[2, 3]" in report.reason
    env_id = "LopsidedMaze-v0"
    gym.register(env_id, entry_point=_LopsidedMaze, max_episode_steps=100)
    try:
        with pytest.warns(UserWarning, match=r"LopsidedMaze-v0, group 'MirrorMaze-v0': the action masks do not commute"):
            MaskablePPO("EquivMlpPolicy", env_id, n_steps=64, policy_kwargs={"net_arch": [16], "group": ENV_ID})
    finally:
        gym.registry.pop(env_id)


def test_the_augmented_buffer_mirrors_the_masks_with_the_actions():
    assert arm_changes("augmented", {}, "ppo_mask")["rollout_buffer_class"] == repr(
        "sb3_equivariant.maskable_buffer.SymmetricMaskableRolloutBuffer"
    )
    model = make("MlpPolicy", rollout_buffer_class=SymmetricMaskableRolloutBuffer)
    model.learn(64)
    buffer = model.rollout_buffer
    _, masks = random_inputs()  # masks of every kind, not only the few of the first 64 steps from the start
    actions = np.array([np.flatnonzero(m)[0] for m in masks])
    buffer.action_masks[:], buffer.actions[:] = masks, actions[:, None]
    batch = next(buffer.get(16))
    masks, actions = batch.action_masks.numpy(), batch.actions.numpy().astype(int).ravel()
    assert masks.shape == (32, 4) and actions.shape == (32,)
    assert (masks[16:] == GROUP.transform_mask(1, masks[:16])).all()
    assert (actions[16:] == GROUP.transform_action(1, actions[:16])).all()
    assert masks[np.arange(32), actions].all()  # every image action is valid under its image mask
    assert not (masks[16:] == masks[:16]).all()  # the masks did move: some are not their own mirror image


def test_export_is_refused_in_one_line(tmp_path):
    with pytest.raises(UserError, match=r"^algorithm ppo_mask: exporting its actor is not supported yet \(the greedy masked"):
        export_actor(make(), tmp_path / "actor.pt", "torchscript")


@pytest.mark.slow
def test_the_maze_is_solved_within_its_budget():
    th.set_num_threads(1)
    env = make_vec_env(ENV_ID, n_envs=4, seed=0)
    model = MaskablePPO("EquivMlpPolicy", env, n_steps=128, batch_size=128, learning_rate=1e-3, ent_coef=0.01, seed=0)
    callback = CumulativeReturnCallback(threshold=0.8, window=20)
    model.learn(30_000, callback=callback)
    assert callback.threshold_timestep is not None
