"""Where the Prolog files are: the checkout's prolog/ and domains/, or their copies in a wheel.

In a checkout (and an editable install) the files live at the top of the repository, where
users edit them. A built wheel carries the same files inside the package as ``hdreprel/_prolog``
and ``hdreprel/_domains`` (see ``[tool.setuptools] package-dir`` in pyproject.toml).
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def _data_dir(wheel_name: str, checkout_name: str) -> Path:
    for candidate in (_PACKAGE / wheel_name, _PACKAGE.parent / checkout_name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        f"hdreprel cannot find its {checkout_name}/ folder (looked in {_PACKAGE / wheel_name} "
        f"and {_PACKAGE.parent / checkout_name}); reinstall the package"
    )


def prolog_dir() -> Path:
    """The folder of the domain-independent Prolog modules (planner, reasoner, loader)."""
    return _data_dir("_prolog", "prolog")


def domains_dir() -> Path:
    """The folder of the bundled domain knowledge files (taxi.pl, craftworld.pl)."""
    return _data_dir("_domains", "domains")
