"""The mapping task of the thesis's chapter 5, for any number of robots.

:func:`mapping_cycle` builds one robot's cycle: sensor management and the map
builder, then object recognition and mapping through the arbiter (object recognition
listed first, so it wins ties), then actuator management.
"""

from __future__ import annotations

from typing import Any

__all__ = ["MappingBoard", "MappingConfig", "mapping_cycle"]
#: Where each public name lives: they load on first use (PEP 562), so importing a light
#: part of the package (its declarations, say) does not bring numpy and the cycle in.
_HOMES = {"MappingBoard": "collective.mapping.board", "MappingConfig": "collective.mapping.board",
          "mapping_cycle": "collective.mapping.cycle"}


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(home), name)
