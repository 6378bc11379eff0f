"""Pair bookkeeping of the panel (pure logic: no bpy, no cvp_rs).

A pair joins one vertex of the source (a mesh object of the imported character and a vertex
index in it) and one vertex of the target mesh object. The panel keeps pairs in a Blender
collection property; every edit goes through :class:`PairList`, so the rules (unique names, no
vertex used twice on one side) are the same here as in ``cvp_rs.load_features``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

FORMAT = "cvp-features/1"


class PairError(ValueError):
    """An edit the pair rules refuse; the message is one line naming the pair."""


@dataclass(frozen=True)
class Pair:
    name: str
    source_object: str
    source_vertex: int
    target_vertex: int
    #: Why the completion or the suggestion added it; "" for a pair the user marked.
    added: str = ""

    @property
    def source_key(self) -> tuple[str, int]:
        return (self.source_object, self.source_vertex)


_SIDES = [("left", "right"), ("Left", "Right"), ("LEFT", "RIGHT"), ("l", "r"), ("L", "R")]
_TOKEN = re.compile(r"(?<![A-Za-z])(left|right|Left|Right|LEFT|RIGHT|l|r|L|R)(?![a-z])")


def mirror_name(name: str) -> str:
    """The name of the same feature on the other side: ``l_hand`` ↔ ``r_hand``, ``hand.L`` ↔
    ``hand.R``, ``LeftFoot`` ↔ ``RightFoot``; a name without a side gets ``_mirror``."""
    swap = {a: b for a, b in _SIDES} | {b: a for a, b in _SIDES}
    out, n = _TOKEN.subn(lambda m: swap[m.group(1)], name)
    return out if n else name + "_mirror"


class PairList:
    """An ordered list of pairs with the feature file's rules."""

    def __init__(self, pairs: Iterable[Pair] = ()):
        self.pairs: list[Pair] = []
        for p in pairs:
            self.add(p.source_object, p.source_vertex, p.target_vertex, p.name, p.added)

    def __len__(self) -> int:
        return len(self.pairs)

    def __iter__(self):
        return iter(self.pairs)

    def __getitem__(self, i: int) -> Pair:
        return self.pairs[i]

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.pairs]

    def index(self, name: str) -> int:
        for i, p in enumerate(self.pairs):
            if p.name == name:
                return i
        raise PairError(f"no pair named '{name}'")

    def free_name(self, base: str = "pair") -> str:
        """`base` if unused, else `base` followed by the first free number."""
        names = set(self.names)
        if base not in names and base != "pair":
            return base
        k = 1 if base == "pair" else 2
        while f"{base}{k}" in names:
            k += 1
        return f"{base}{k}"

    def _check(self, pair: Pair, skip: int | None = None) -> None:
        if not pair.name.strip():
            raise PairError("a pair needs a name")
        if pair.source_vertex < 0 or pair.target_vertex < 0:
            raise PairError(f"pair '{pair.name}': vertex indices must be ≥ 0")
        for i, p in enumerate(self.pairs):
            if i == skip:
                continue
            if p.name == pair.name:
                raise PairError(f"pair '{pair.name}': the name is used twice")
            if p.source_key == pair.source_key:
                raise PairError(
                    f"pair '{pair.name}': source vertex {pair.source_vertex} of '{pair.source_object}' "
                    f"is already used by pair '{p.name}'"
                )
            if p.target_vertex == pair.target_vertex:
                raise PairError(
                    f"pair '{pair.name}': target vertex {pair.target_vertex} is already used by "
                    f"pair '{p.name}'"
                )

    def add(
        self, source_object: str, source_vertex: int, target_vertex: int, name: str = "", added: str = ""
    ) -> Pair:
        pair = Pair(name or self.free_name(), source_object, int(source_vertex), int(target_vertex), added)
        self._check(pair)
        self.pairs.append(pair)
        return pair

    def rename(self, i: int, name: str) -> Pair:
        pair = replace(self.pairs[i], name=name)
        self._check(pair, skip=i)
        self.pairs[i] = pair
        return pair

    def remove(self, i: int) -> Pair:
        return self.pairs.pop(i)

    def move(self, i: int, j: int) -> None:
        self.pairs.insert(j, self.pairs.pop(i))

    def clear_added(self) -> int:
        """Drops the pairs the completion or suggestion added; returns how many."""
        before = len(self.pairs)
        self.pairs = [p for p in self.pairs if not p.added]
        return before - len(self.pairs)


def features_document(
    pairs: Sequence[Pair],
    source_positions: Sequence[Sequence[float]],
    target_positions: Sequence[Sequence[float]],
    source_file: str,
    target_file: str,
    target_coordinates: str = "the file's own coordinates",
) -> dict:
    """A ``cvp-features/1`` document: per pair its name, the source position (the rig's POSITION
    space), the target position (`target_coordinates`) and, for added pairs, the reason."""
    if not (len(pairs) == len(source_positions) == len(target_positions)):
        raise ValueError("one source and one target position per pair")
    out = []
    for p, s, t in zip(pairs, source_positions, target_positions):
        e: dict = {"name": p.name, "source": [float(x) for x in s], "target": [float(x) for x in t]}
        if p.added:
            e["added"] = p.added
        out.append(e)
    return {
        "format": FORMAT,
        "source_file": source_file,
        "target_file": target_file,
        "coordinates": "source: the skinned mesh's POSITION space (bind pose as stored); "
        f"target: {target_coordinates}",
        "written_by": "cvp-rs Blender add-on",
        "pairs": out,
    }
