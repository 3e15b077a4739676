"""Old public names kept for one release: a module-level ``__getattr__`` that warns.

A module that renamed a class keeps the old name importable with::

    __getattr__ = deprecated_names(__name__, {"BusConfig": "CanBusConfig"})

Looking the old name up (``from module import BusConfig`` included) emits a
:class:`DeprecationWarning` naming the new one and returns the new object; a dotted new
name (``"MasterState.DRIVES_ENABLED"``) is resolved attribute by attribute.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable, Mapping


def deprecated_names(module: str, renamed: Mapping[str, str]) -> Callable[[str], object]:
    """The ``__getattr__`` of ``module`` answering each old name of ``renamed`` (old → new)."""

    def __getattr__(name: str) -> object:
        new = renamed.get(name)
        if new is None:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        warnings.warn(f"{module}.{name} is deprecated, use {module}.{new} (the old name goes "
                      "in the next release)", DeprecationWarning, stacklevel=2)
        obj: object = sys.modules[module]
        for part in new.split("."):
            obj = getattr(obj, part)
        return obj

    return __getattr__
