"""
``"EquivMlpPolicy"`` for SB3's algorithms and sb3-contrib's TQC, registered without importing either: ``import
sb3_equivariant`` registers at once with a library already imported, and with any other as soon as it is imported.
So the parts that need only numpy and gymnasium (``sb3_equivariant.groups``) never pull in torch or SB3.
"""

from __future__ import annotations

import importlib
import importlib.abc
import sys

#: Each library, and the module whose import registers the policies with it
REGISTERS = {"stable_baselines3": "sb3_equivariant.policies", "sb3_contrib": "sb3_equivariant.policies.tqc"}
_pending: dict[str, str] = {}


class _ThenRegister(importlib.abc.Loader):
    """A library's own loader, followed by the import that registers the policies with it."""

    def __init__(self, loader: importlib.abc.Loader, registers: str) -> None:
        self._loader, self._registers = loader, registers

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        importlib.import_module(self._registers)

    def __getattr__(self, name: str):  # resource readers, get_source, ... of the library's loader
        return getattr(self._loader, name)


class _RegisterOnImport(importlib.abc.MetaPathFinder):
    """Finds a pending library with the other finders and hands back its spec with ``_ThenRegister``."""

    def find_spec(self, fullname: str, path=None, target=None):
        if fullname not in _pending:
            return None
        for finder in sys.meta_path:
            if finder is not self and hasattr(finder, "find_spec"):
                spec = finder.find_spec(fullname, path, target)
                if spec is not None and spec.loader is not None:
                    spec.loader = _ThenRegister(spec.loader, _pending.pop(fullname))
                    return spec
        return None


def install() -> None:
    """Register with the libraries already imported; register with the others when they are."""
    for library, registers in REGISTERS.items():
        if library in sys.modules:
            importlib.import_module(registers)
        else:
            _pending[library] = registers
    if _pending and not any(isinstance(finder, _RegisterOnImport) for finder in sys.meta_path):
        sys.meta_path.insert(0, _RegisterOnImport())
