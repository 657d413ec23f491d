"""Table I of both papers (SPEC 3.3): which detector classes move (dynamic) and which are alive.

The detector speaks COCO ("motorcycle", "airplane", "sports_ball"), the papers' table speaks VOC-ish
("motorbike", "aeroplane", "sports ball"); both must hit the same entry, or a motorbike would never be
tracked. Names are compared through ``class_key``: lower case, separators (space, ``_``, ``-``) dropped,
known aliases folded. ``ClassesParams`` (the config's ``classes`` section) holds the lists.
"""
from __future__ import annotations

import functools
import re
from typing import Iterable, Mapping, Optional

from pydantic import Field

from perception.params import Params

# The papers' Table I, spelled as printed.
TABLE_I_DYNAMIC: tuple[str, ...] = (
    "person", "bicycle", "car", "motorbike", "aeroplane", "bus", "train", "truck", "boat", "bird", "cat",
    "dog", "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "frisbee", "snowboard",
    "sports ball", "skateboard", "surfboard", "tennis racket", "chair",
)
TABLE_I_ALIVE: tuple[str, ...] = (
    "person", "bird", "cat", "dog", "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe",
)

# Variant key -> canonical key (keys are already separator-free lower case).
ALIASES: dict[str, str] = {
    "motorcycle": "motorbike",
    "airplane": "aeroplane",
    "couch": "sofa",
    "tv": "tvmonitor",
}

_SEPARATORS = re.compile(r"[\s_\-]+")


def class_key(name: str, aliases: Mapping[str, str] = ALIASES) -> str:
    """The comparison key of a class name: 'Sports_Ball' -> 'sportsball', 'motorcycle' -> 'motorbike'."""
    if not isinstance(name, str):
        raise TypeError(f"class name must be a string, got {type(name).__name__}")
    key = _SEPARATORS.sub("", name.strip().lower())
    return aliases.get(key, key)


class ClassTable:
    """Dynamic / alive lookup over a configured class list (default: the papers' Table I).

    ``alive`` is looked up on its own (Table I's alive classes are all dynamic, but the table does not
    force it). Unknown names are neither dynamic nor alive: an unlisted class is treated as static
    furniture, which the tracker ignores.
    """

    def __init__(self, dynamic: Iterable[str] = TABLE_I_DYNAMIC, alive: Iterable[str] = TABLE_I_ALIVE,
                 extra_aliases: Optional[Mapping[str, str]] = None) -> None:
        self._aliases = dict(ALIASES)
        for variant, canonical in (extra_aliases or {}).items():
            self._aliases[class_key(variant, {})] = class_key(canonical, {})
        # a tracker asks per token: names are remembered (1024 distinct; a detector has ~80)
        self._cached_key = functools.lru_cache(maxsize=1024)(functools.partial(class_key, aliases=self._aliases))
        self._dynamic = frozenset(self._keys(dynamic, "dynamic"))
        self._alive = frozenset(self._keys(alive, "alive"))

    def _keys(self, names: Iterable[str], what: str) -> list[str]:
        if isinstance(names, str):
            raise TypeError(f"{what}: expected a list of class names, got the single string {names!r}")
        keys = []
        for n in names:
            k = self.key(n)
            if not k:
                raise ValueError(f"{what}: empty class name {n!r}")
            keys.append(k)
        return keys

    def key(self, name: str) -> str:
        """The comparison key of ``name`` under this table's aliases."""
        return self._cached_key(name) if isinstance(name, str) else class_key(name, self._aliases)

    def is_dynamic(self, name: str) -> bool:
        return self.key(name) in self._dynamic

    def is_alive(self, name: str) -> bool:
        return self.key(name) in self._alive

    def same_class(self, a: str, b: str) -> bool:
        """True when two detector names are the same entry ('motorcycle' vs 'motorbike')."""
        return self.key(a) == self.key(b)

    def __repr__(self) -> str:
        return f"ClassTable(dynamic={sorted(self._dynamic)}, alive={sorted(self._alive)})"


class ClassesParams(Params):
    """The ``classes`` section: which detector classes are dynamic and which alive (default: Table I)."""

    dynamic: list[str] = Field(default_factory=lambda: list(TABLE_I_DYNAMIC))
    alive: list[str] = Field(default_factory=lambda: list(TABLE_I_ALIVE))

    def table(self) -> ClassTable:
        return ClassTable(self.dynamic, self.alive)
