"""The scenarios shipped with dsmpc (``scenarios/*.toml`` of the repository), embedded in the
package so that they load without the repository::

    >>> import dsmpc.scenarios
    >>> sc = dsmpc.scenarios.load("dcdc_paper")
    >>> sorted(dsmpc.scenarios.names())[:2]
    ['dcdc', 'dcdc_paper']
"""

from __future__ import annotations

from . import _dsmpc
from ._dsmpc import Scenario

_SHIPPED = dict(_dsmpc.shipped_scenarios())


def names() -> list[str]:
    """The shipped scenarios' names (``dcdc``, ``dcdc_paper``, ``masses``, ...)."""
    return list(_SHIPPED)


def text(name: str) -> str:
    """The TOML text of the shipped scenario ``name``."""
    try:
        return _SHIPPED[name]
    except KeyError:
        raise KeyError(f"no shipped scenario {name!r}; the shipped ones are {names()}") from None


def load(name: str) -> Scenario:
    """The shipped scenario ``name``, loaded and validated."""
    return _dsmpc.load_toml(text(name), f"{name}.toml")


__all__ = ["load", "names", "text"]
