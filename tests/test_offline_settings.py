"""
The offline commands' settings: what ``collect`` and ``dt-train`` are asked to do, checked once where they are made,
and the group ``dt-train`` measures a model's equivariance error to.
"""

from __future__ import annotations

from sb3_equivariant.groups import GroupSpec, get_group
from sb3_equivariant.offline.train import measured_group


# ------------------------------------------------------------------------------------------------ the measured group
def test_dt_train_measures_the_group_of_a_name_with_a_gait_clock():
    clocked = measured_group("InvertedPendulum-v5+clock")
    assert isinstance(clocked, GroupSpec) and clocked is get_group("InvertedPendulum-v5+clock")
    assert clocked.obs_dim == get_group("InvertedPendulum-v5").obs_dim + 2  # the clock's (cos, sin)


def test_dt_train_measures_a_registered_finite_group_and_nothing_else():
    assert measured_group("CartPole-v1") is get_group("CartPole-v1")
    assert measured_group("Reacher-v5/C8") is get_group("Reacher-v5/C8")
    assert measured_group("Reacher-v5/SO2") is None  # the continuous rotation group: no finite group to transform by
    assert measured_group("NoSuchEnv-v0") is None
