"""
The package's policy names (``"EquivMlpPolicy"``, ...) for the algorithms of ``sb3_equivariant.algorithms``, in SB3's
and sb3-contrib's classes, registered without importing either: ``import sb3_equivariant`` registers at once with a
library already imported, and with any other as soon as it is imported. So the parts that need only numpy and
gymnasium (``sb3_equivariant.groups``) never pull in torch or SB3.
"""

from __future__ import annotations

import importlib.abc
import sys

from sb3_equivariant.algorithms import libraries, policies_being_imported, register_policies

#: The libraries not imported yet whose algorithms get their policy names when they are
_pending: set[str] = set()


def _register(library: str) -> None:
    """Register the policies of a library's algorithms, unless their module is being imported: it registers them."""
    if not policies_being_imported(library):
        register_policies(library)


class _ThenRegister(importlib.abc.Loader):
    """A library's own loader, followed by the registration of the policies of its algorithms."""

    def __init__(self, loader: importlib.abc.Loader, library: str) -> None:
        self._loader, self._library = loader, library

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        _register(self._library)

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
                    _pending.discard(fullname)
                    spec.loader = _ThenRegister(spec.loader, fullname)
                    return spec
        return None


def install() -> None:
    """Register with the libraries already imported; register with the others when they are."""
    for library in libraries():
        if library in sys.modules:
            _register(library)
        else:
            _pending.add(library)
    if _pending and not any(isinstance(finder, _RegisterOnImport) for finder in sys.meta_path):
        sys.meta_path.insert(0, _RegisterOnImport())
