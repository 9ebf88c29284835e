"""MuJoCo Warp's fixed buffers (``physics.impl = "warp"``): the room for contacts and
constraint rows a batch of worlds gets (``contact_room``, ``warp_data``), and the overflow bits
that say a world lost some (``OVERFLOW_MASK``: such a world is never scored, ``rollout``)."""

from __future__ import annotations

from mujoco import mjx

from nao_mjx import runtime


def _overflow_mask() -> int:
    """Warp's overflow bits that mean lost contacts or constraints (not the solver's
    iteration count)."""
    try:
        from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType
    except Exception:  # noqa: BLE001 - no warp-lang: the bits are never read
        return 0
    return int(OverflowType.NEFC | OverflowType.NARROWPHASE | OverflowType.BROADPHASE
               | OverflowType.NJMAX_NNZ | OverflowType.CONTACT_MATCH)


OVERFLOW_MASK = _overflow_mask()

# Up to this many active contacts a world (the seated robot has 3-12; a fallen one up to ~30)
# and constraint rows a world (4 per pyramidal contact, plus joint limits and the coupling).
CONTACTS_PER_WORLD = 48
ROWS_PER_WORLD = 240


def contact_room(num_worlds: int) -> tuple[int, int]:
    """(contacts over all ``num_worlds`` worlds, constraint rows a world)."""
    return CONTACTS_PER_WORLD * num_worlds, ROWS_PER_WORLD


def warp_data(c_model, num_worlds: int):
    """An initial MuJoCo Warp ``mjx.Data`` of the physics model (``Scene.c_model``) for a
    batch of ``num_worlds`` worlds, its buffers sized by ``contact_room``."""
    naconmax, njmax = contact_room(num_worlds)
    return mjx.make_data(c_model, impl="warp", naconmax=naconmax, njmax=njmax,
                         device=runtime.local_device())
