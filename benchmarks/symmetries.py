"""
``check_symmetry`` on every built-in group: the verdict and the gaps behind it, 200 sampled states, seed 0.
Writes ``benchmarks/results/symmetries.md``.

    python benchmarks/symmetries.py [--states 200]
"""

import argparse
import sys
import warnings
from pathlib import Path

import gymnasium as gym

from sb3_equivariant.groups import RotationSpec, check_symmetry, get_group, list_groups
from sb3_equivariant.groups.mujoco_mirror import MirrorError, make_symmetric, mirror_asymmetries, mirror_group
from sb3_equivariant.groups.registry import WALKER_MIRRORS

#: MuJoCo walkers without a mirror: what the derivation says of them
NO_MIRROR = {"Hopper-v5": (1, -1, 1), "HalfCheetah-v5": (1, -1, 1)}

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "symmetries.md"


def _order(spec) -> str | int:
    """The group's order, or its name for a continuous group (SO(2), O(2): checked at random angles)."""
    return spec.group_name if isinstance(spec, RotationSpec) else spec.order


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--states", type=int, default=200)
    args = parser.parse_args()
    warnings.filterwarnings("ignore", category=DeprecationWarning)  # the v4 envs
    lines = [
        "# Built-in groups under `check_symmetry`",
        "",
        f"Command: `python benchmarks/symmetries.py --states {args.states}`. For every sampled state and non-identity "
        "element, one simulator copy steps from the state and one from its image; gaps are maxima of absolute "
        "differences (next observation against the transformed next observation, the observations before stepping, "
        "rewards), the relative gap is over one step's mean movement of the observation. Continuous groups (SO(2), "
        "O(2)) are compared at 8 random angles per state (O(2): half of them reflected).",
        "",
        "| registry name | order | verdict | next-state gap | relative gap | gap before stepping | reward gap | "
        "termination mismatches |",
        "|---|---|---|---|---|---|---|---|",
    ]
    notes = []
    for name in list_groups():
        spec = get_group(name)
        report = check_symmetry(name.split("/")[0], name, n_states=args.states, seed=0)
        if report.verdict == "unchecked":
            lines.append(f"| {name} | {_order(spec)} | unchecked | | | | | |")
            notes.append(f"- {name}: {report.reason}")
        else:
            lines.append(
                f"| {name} | {_order(spec)} | {report.verdict} | {report.max_abs_gap:.1e} | {report.relative_gap:.2%} | "
                f"{report.max_obs_gap:.1e} | {report.max_reward_gap:.1e} | "
                f"{report.termination_mismatches}/{report.n_comparisons} |"
            )
        print(lines[-1], flush=True)
        if name in WALKER_MIRRORS:
            found = mirror_asymmetries(name, WALKER_MIRRORS[name])
            notes.append(
                f"- {name}: derived from the MuJoCo model; parameters that differ between mirror images: "
                f"{'; '.join(found) if found else 'none'}"
            )
    for name in ("Humanoid-v5", "HumanoidStandup-v5"):
        env = gym.make(name)
        removed = make_symmetric(env, WALKER_MIRRORS[name])
        report = check_symmetry(env, name, n_states=args.states, seed=0)
        notes.append(
            f"- {name} made symmetric with `make_symmetric` ({len(removed)} parameters of the right side set to "
            f"the left's): {report.summary()}"
        )
    for name, reflection in NO_MIRROR.items():
        try:
            mirror_group(name, reflection)
        except MirrorError as error:
            notes.append(f"- {name}: no group. {error}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join([*lines, "", *notes]) + "\n")
    print(f"wrote {RESULTS.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
