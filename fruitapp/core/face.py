"""A package's public face: the names other packages and users may import from it (``__all__``), each
loaded from its module when first asked for (PEP 562), so importing a package costs no more than its
docstring, and the torch- or plotly-heavy modules load only when a name of theirs is used.

    __all__, __getattr__ = public_face(__name__, {"module": ("Name", ...), ...})

``tests/test_architecture.py`` checks that every name one package, the benchmarks or the notebooks
import from another package's modules is on that package's face.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def public_face(package: str, modules: Mapping[str, tuple[str, ...]]) -> tuple[list[str], Callable[[str], Any]]:
    """``__all__`` and the module ``__getattr__`` of ``package``, from each module's public names."""
    home = {name: module for module, names in modules.items() for name in names}

    def attribute(name: str) -> Any:
        if name not in home:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{home[name]}"), name)

    return sorted(home), attribute
