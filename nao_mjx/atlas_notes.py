"""What the atlas tells a run before it starts, beyond its poses: where the atlas's own
searches held less than the target (``outlook``), and where an entry holds less under another
contact model than in the protocol's checks (``contact_note``). The CLI prints both as
``note:`` lines (``nao_mjx.progress``)."""

from __future__ import annotations

from nao_mjx.atlas import REACH_CM, SAME_HEIGHT_CM, _sides, nearest
from nao_mjx.atlas_files import SHIPPED, load_atlas
from nao_mjx.contact_models import OTHER_MODELS


def outlook(obj: str, height_cm: float, path=SHIPPED, target: float = 1.0) -> str | None:
    """In words, where the atlas's own searches held less than ``target`` at ``height_cm``:
    the entry there, or else the nearest below and above (within ``REACH_CM``) when every one
    of them holds less; None where one holds the target or none is near."""
    entries = load_atlas(path)
    here = nearest(entries, obj, height_cm, SAME_HEIGHT_CM)
    around = [here] if here is not None else [
        side[0] for side in _sides(entries, obj, height_cm, REACH_CM) if side]
    if not around or any(e["verified_fitness"] >= target - 1e-6 for e in around):
        return None
    what = " and ".join(f"{e['height_cm']:g}" for e in around)
    held = " and ".join(f"{e['verified_fitness']:.1f}" for e in around)
    return (f"the atlas's {obj} entr{'y' if len(around) == 1 else 'ies'} at {what} cm "
            f"hold{'s' if len(around) == 1 else ''} F {held}: the atlas has no pose that holds "
            f"F = {target:g} there, so this run may end without one")


_MODEL_WORDS = {"elliptic": "on MuJoCo's elliptic friction cone", "noslip20": "with noslip"}


def contact_note(obj: str, height_cm: float, path=SHIPPED) -> str | None:
    """In words, where the atlas's entry at ``height_cm`` holds less under another contact
    model than it states (README, "Other contact models"); None where it holds as much under
    every model it records, records none, or there is no entry at that height."""
    e = nearest(load_atlas(path), obj, height_cm, SAME_HEIGHT_CM)
    other = {} if e is None else e.get(OTHER_MODELS) or {}
    if not any(f < e["verified_fitness"] - 1e-6 for f in other.values()):
        return None
    held = " and ".join(f"F {f:.1f} {_MODEL_WORDS.get(name, name)}"
                        for name, f in sorted(other.items()))
    return (f"the atlas's {obj} {e['height_cm']:g} cm pose holds F "
            f"{e['verified_fitness']:.1f} in these checks but {held} (README, \"Other contact "
            f"models\"): on a real {obj} it may hold less")
