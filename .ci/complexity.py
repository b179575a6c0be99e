"""
Cyclomatic complexity as radon counts it (boolean operators and comprehensions included): every function and method
under the given folders has at most 15. Prints each offender as ``path:line name complexity`` and exits 1.

Usage: ``python .ci/complexity.py sb3_equivariant [more folders]``
"""

import sys
from pathlib import Path

from radon.complexity import cc_visit
from radon.visitors import Class, Function

HIGHEST = 15


def blocks(source: str) -> list[Function]:
    """Every function and method of a module, closures and the methods of nested classes included."""
    found: dict[tuple[int, str], Function] = {}
    pending = list(cc_visit(source))
    while pending:
        block = pending.pop()
        if isinstance(block, Class):
            pending.extend(block.methods)
            pending.extend(block.inner_classes)
        elif (block.lineno, block.fullname) not in found:
            found[block.lineno, block.fullname] = block
            pending.extend(block.closures)
    return sorted(found.values(), key=lambda b: b.lineno)


def offenders(folder: Path) -> list[str]:
    """``path:line name complexity`` for each function of a folder's Python files above the highest complexity."""
    lines = []
    for path in sorted(folder.rglob("*.py")):
        for block in blocks(path.read_text()):
            if block.complexity > HIGHEST:
                lines.append(f"{path}:{block.lineno} {block.fullname} {block.complexity}")
    return lines


def main(folders: list[str]) -> int:
    found = [line for folder in folders for line in offenders(Path(folder))]
    for line in found:
        print(line)
    if found:
        print(f"{len(found)} function(s) above complexity {HIGHEST} (radon): split them", file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["sb3_equivariant"]))
