"""Second poses: verified poses at an atlas entry's height that the atlas ranked below its
entry (``atlas_entry.better``), kept in ``atlas.json`` under ``KEY`` and offered by step 0
right after the entry (``atlas.starts_for``), before the neighbours carried there.

Why: a run's step 0 ends at a pose holding a share p of single worlds about p ** 16 of the
time, and the atlas ranks an entry by more than p: a pose that holds its level under more of
the other contact models comes first. So a try ranked below its entry can hold more worlds
(ball 16 cm: the entry holds 47 of its 49 worlds and 9 of 16 seeds' step 0; a later try 49 of
49, 0.8 under noslip where the entry holds 1.0). Kept as the entry's second, it is a pose
checked at that height as every entry is, where a neighbour's carried there is not. An
alternate has passed every check an entry passes (``qualifies``: both checks at F = 1, its
world shares measured and over the floor, seated in the independent check, the entry's
placement); ``benchmarks/recheck_atlas.py --alternates`` re-checks them.
"""

from __future__ import annotations

import json
from pathlib import Path

from nao_mjx import placement
from nao_mjx.atlas_entry import (better, holds_every_level, is_pose_of, limbs_overlap,
                                 start_pose)
from nao_mjx.shares import below_floor

KEY = "alternates"
# The most an entry keeps: each one that fails a run's check costs that check (5-10 s on
# 2 cores) before the neighbours are tried.
PER_HEIGHT = 2


def load(path) -> list[dict]:
    """The alternates of an ``atlas.json`` ([] where it has none, or there is no file)."""
    path = Path(path)
    if not path.is_file():
        return []
    return list(json.loads(path.read_text()).get(KEY, []))


def same_height(a: dict, b: dict) -> bool:
    """Are ``a`` and ``b`` of one object and height (an entry and its alternates)?"""
    return a["object"] == b["object"] and abs(a["height_cm"] - b["height_cm"]) < 1e-6


def qualifies(entry: dict, kept: dict | None) -> bool:
    """May ``entry`` (a try at ``kept``'s height) be kept as ``kept``'s second: F = 1 in both
    its checks, its own world share measured and not ``below_floor``, seated in the
    independent check, its limbs apart (``limbs_overlap``: the atlas and ``merge_tries.py``
    measure every try; an atlas written before they did has none measured), set down where
    ``kept`` is, and not ``kept``'s pose?"""
    if kept is None or not same_height(entry, kept) or not holds_every_level(entry):
        return False
    if limbs_overlap(entry):
        return False
    if not entry.get("worlds_holding") or below_floor(entry):
        return False
    if entry.get("independent_check") != "seated at rest":
        return False
    offset = placement.of(entry)
    return offset == placement.of(kept) and not is_pose_of(kept, start_pose(entry), offset)


def ranked(alternates: list[dict], kept: dict | None) -> list[dict]:
    """The alternates of ``kept``'s height that ``qualifies`` against it, best first
    (``atlas_entry.better``), each pose once, at most ``PER_HEIGHT``."""
    out = []
    for a in (a for a in alternates if qualifies(a, kept)):
        if any(is_pose_of(o, start_pose(a), placement.of(a)) for o in out):
            continue
        at = next((i for i, o in enumerate(out) if better(o, a)), len(out))
        out.insert(at, a)
    return out[:PER_HEIGHT]


def merged(alternates: list[dict], kept: dict, tries: list[dict]) -> list[dict]:
    """``alternates`` with those of ``kept``'s height ranked again over themselves and
    ``tries`` (the other poses checked there: tries not kept, an entry replaced), the rest
    untouched."""
    here = [a for a in alternates if same_height(a, kept)]
    others = [a for a in alternates if not same_height(a, kept)]
    return others + ranked(here + [t for t in tries if t is not None], kept)
