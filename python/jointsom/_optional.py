"""Imports of optional dependencies, each failing with the extra that
installs it.

The extras are declared in ``pyproject.toml``: ``plot`` (matplotlib, for
``jointsom plot`` and :mod:`jointsom.plots`), ``paper`` (what
:mod:`jointsom.paper` needs: matplotlib and scikit-learn) and ``dask``
(``distributed``, for ``--executor dask://HOST:PORT``).
"""

from __future__ import annotations

import importlib

from .errors import MissingDependencyError

__all__ = ["import_optional", "EXTRAS"]

#: The extras of pyproject.toml and the distributions each installs, by
#: the module that is imported.
EXTRAS = {
    "plot": {"matplotlib": "matplotlib"},
    "paper": {"matplotlib": "matplotlib", "sklearn": "scikit-learn"},
    "dask": {"distributed": "distributed"},
}


def import_optional(module: str, *, extra: str, purpose: str):
    """``importlib.import_module(module)``, or a
    :class:`~jointsom.errors.MissingDependencyError` (an ``ImportError``)
    saying that ``purpose`` needs it and which extra installs it.

    ``module`` may be a submodule (``"matplotlib.pyplot"``); the extra is
    looked up by its top-level package.
    """
    top = module.split(".")[0]
    package = EXTRAS[extra][top]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDependencyError(
            f"{purpose} needs {package}, an optional dependency of jointsom that is not installed "
            f"({type(exc).__name__}: {exc}); install it with: pip install 'jointsom[{extra}]'",
            name=top, extra=extra,
        ) from exc
