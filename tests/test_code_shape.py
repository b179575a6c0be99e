"""
The package's code keeps its shape: no function body (its docstring aside) longer than 60 lines, layers that import
only downwards, and a library that works without the packages only its tooling needs.
"""

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "sb3_equivariant"
LONGEST = 60


def body_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    first = node.body[0]
    docstring = isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str)
    start = first.end_lineno + 1 if docstring and len(node.body) > 1 else first.lineno
    return node.end_lineno - start + 1


def test_no_function_is_longer_than_60_lines():
    long = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and body_lines(node) > LONGEST:
                long.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {node.name} ({body_lines(node)} lines)")
    assert not long, "split these functions: " + "; ".join(long)


#: The library's layers, and what each may import: the package's own layers and third-party packages
LIBRARY = (
    "groups",
    "nn",
    "policies",
    "buffers",
    "vec_normalize",
    "callbacks",
    "metrics",
    "export",
    "wrappers",
    "envs",
    "construction",
    "registration",
    "algorithms",
    "errors",
    "files",
    "extras",
    "__init__",
)
TOOLING = ("experiments", "offline", "cli")
FORBIDDEN = {
    "groups": {"torch", "stable_baselines3", "sb3_contrib"} | {f"sb3_equivariant.{m}" for m in (*LIBRARY, *TOOLING)},
    "nn": {"stable_baselines3", "sb3_contrib", "gymnasium"} | {f"sb3_equivariant.{m}" for m in (*LIBRARY, *TOOLING)},
    **{m: {"rl_zoo3", "minari", "ray"} | {f"sb3_equivariant.{t}" for t in TOOLING} for m in LIBRARY[2:]},
    "experiments": {"sb3_equivariant.offline", "sb3_equivariant.cli"},
    "offline": {"sb3_equivariant.cli"},
}
#: What a layer may import of the package whatever its rule says (``groups`` and ``nn`` build on ``groups``)
ALLOWED = {"groups": {"sb3_equivariant.groups"}, "nn": {"sb3_equivariant.groups", "sb3_equivariant.nn"}}


def imports(path: Path) -> set[str]:
    """Every module a file imports, at its top or inside a function."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_the_layers_import_only_downwards():
    """``groups`` knows no torch, ``nn`` no SB3, the library none of the tooling, ``experiments`` not the offline part."""
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        layer = parts[0]
        for name in sorted(imports(path)):
            allowed = any(name == a or name.startswith(a + ".") for a in ALLOWED.get(layer, ()))
            if not allowed and any(name == f or name.startswith(f + ".") for f in FORBIDDEN.get(layer, ())):
                wrong.append(f"{path.relative_to(PACKAGE.parent)} imports {name}")
    assert not wrong, "; ".join(wrong)


def python_output(script: str) -> str:
    """What a fresh Python process prints running ``script``, which must succeed."""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_library_works_without_the_tooling_packages():
    """With rl_zoo3, Minari and Ray unimportable, the library imports, builds and trains an equivariant agent."""
    script = (
        "import sys\n"
        "for name in ('rl_zoo3', 'minari', 'ray'):\n"
        "    sys.modules[name] = None\n"
        "from stable_baselines3 import PPO\n"
        "import sb3_equivariant\n"
        "from sb3_equivariant import buffers, callbacks, export, metrics, vec_normalize, wrappers\n"
        "model = PPO('EquivMlpPolicy', 'CartPole-v1', n_steps=64, batch_size=32, policy_kwargs={'net_arch': [8]}, seed=0)\n"
        "model.learn(64)\n"
        "print(metrics.policy_equivariance_error(model, model.env.reset()))\n"
    )
    assert float(python_output(script).split()[-1]) < 1e-6


def test_the_command_line_parses_its_arguments_without_torch_or_scipy():
    """A mistyped option is refused in about a second: building the parser imports neither torch, SB3 nor scipy."""
    script = (
        "import sys\n"
        "from sb3_equivariant.cli import build_parser\n"
        "build_parser()\n"
        "print(sorted(m for m in ('torch', 'stable_baselines3', 'scipy', 'rl_zoo3') if m in sys.modules))\n"
    )
    assert python_output(script).splitlines()[-1] == "[]"
