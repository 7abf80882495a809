"""The trim file: where aerobat-trim (scripts/trim.py) writes the default scenario's flights, read once.

The scenario's defaults come from it (the trimmed start, the pitch reference, the turbulence's airspeed);
`free_flight` reads the file once per process (again only if the file changes), so building scenarios
does not read it each time, and importing this module imports nothing heavy.
"""

from __future__ import annotations

import copy
import functools
import json
from pathlib import Path

TRIM_FILE = Path(__file__).parents[1] / "models" / "trim.json"
"""Where scripts/trim.py writes the trim of the default scenario."""


@functools.lru_cache(maxsize=8)
def _read(path: str, modified_ns: int) -> dict:
    return json.loads(Path(path).read_text())


def read_trim(path: str | Path = TRIM_FILE) -> dict:
    """The whole trim file `path` (a copy: the caller may change it)."""
    path = Path(path)
    return copy.deepcopy(_read(str(path.resolve()), path.stat().st_mtime_ns))


def free_flight(path: str | Path = TRIM_FILE) -> dict:
    """The free robot's periodic flight in the trim file `path` ("free_flight": its state at a cycle's start,
    regulator lengths, Wagner lag states, mean pitch and velocity, ...), a copy."""
    return read_trim(path)["free_flight"]
