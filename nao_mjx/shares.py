"""World shares: of single held-out worlds, each on its own, how many hold a pose's level
(``world_share``, ``world_holds``; measured for an entry at its height and carried
``SIDE_CM`` either way by ``atlas_entry.with_share`` and ``side_shares``); an entry's fraction
(``share_of``, pooled: ``band_share``) and the floor its level must meet to count
(``SHARE_FLOOR``, ``below_floor``). What ``atlas_entry.better`` and ``settled`` rank by after
the checks."""

from __future__ import annotations

# The check number of an entry's world share (``world_share``): beyond the second check, and
# apart from ``benchmarks/recheck_atlas.py``'s fresh worlds, which stay a test no choice of
# entry has seen.
SHARE_CHECK = 1 << 21
# Held-out worlds of ``world_share``, besides the nominal one. A run's check is the nominal
# world and 16 more, each to hold every level: a start holding a share p of single worlds
# passes it about p ** 17 of the time (0.96 ** 17 = 0.5, 0.99 ** 17 = 0.84), so step 0 between
# entries needs p near 1, and 48 worlds tell 0.96 from 1 (2 fail where 0.96 holds).
SHARE_WORLDS = 48
# The least share of ``world_share``'s worlds an entry must hold its level in for that level to
# count (``below_floor``). A pose holding a share p passes a run's check about p ** 17 of the
# time and both checks p ** 34: at p = 0.9, 17 % and 3 %, so a pose below the floor that passed
# both is mostly the luck of a search that stops at the first pose to pass; and set down on a
# real seat it fails about one time in ten. A pose truly holding 0.97 of worlds measures at
# least 45 of 49 (0.92, over the floor) 98 % of the time. The thirty-sixth session's ball
# 18.625 cm pose passed both checks and 17 fresh worlds and held 41 of 49 (NOTES, "The ball's
# frontier"); every shipped entry holds 46 or more.
SHARE_FLOOR = 0.9


def world_share(scene, config, genome, levels: int, seed: int,
                seat_height_cm: float) -> list[int]:
    """[k, n]: of the nominal world and ``SHARE_WORLDS`` held-out worlds (``world_holds``),
    the k worlds in which ``genome`` holds ``levels`` levels. What ``atlas_entry.better``
    prefers among entries of one level: a pose that fails some worlds of the variation ranges
    fails a run's check now and then."""
    held = world_holds(scene, config, genome, levels, seed, seat_height_cm)
    return [int(sum(held)), len(held)]


def world_holds(scene, config, genome, levels: int, seed: int,
                seat_height_cm: float) -> list[bool]:
    """Whether ``genome`` holds ``levels`` levels in each world of ``share_worlds`` (nominal
    first), each world on its own (``verification.world_holds``: at the full ladder every
    level and the final hold; below it the levels and then at rest)."""
    from nao_mjx import scoring, verification

    wide, key = share_worlds(config, seed)
    fitness = scoring.fitness_of_levels(levels, config.fitness.num_levels)
    v = verification.verify(scene, wide, genome, fitness, key,
                            seat_height_cm=seat_height_cm, world_levels=levels)
    holding(v, levels)  # raises where the check was not asked about these levels
    return list(v["world_holds"]["worlds"])


def share_worlds(config, seed: int, check: int = SHARE_CHECK, worlds: int | None = None):
    """(config, key) of ``world_share``'s check: ``worlds`` (default ``SHARE_WORLDS``)
    held-out worlds, the check number ``check`` of the run's stream
    (``verification.verification_worlds`` draws them)."""
    from nao_mjx import config as config_lib
    from nao_mjx import verification

    worlds = SHARE_WORLDS if worlds is None else worlds
    wide = config_lib.merge(config, {"verify": {"num_worlds": worlds}})
    return wide, verification.verification_key(seed, check)


def holding(v: dict, levels: int) -> list[int]:
    """[k, n]: of a check's worlds (``verification.verify``'s report ``v``, asked for
    ``world_levels=levels``: the nominal and the held-out ones), the k that hold ``levels``
    levels, each world on its own."""
    held = v.get("world_holds")
    if held is None or held["levels"] != levels:
        raise ValueError(f"the check was not asked which worlds hold {levels} levels "
                         "(verification.verify(..., world_levels=...))")
    return [int(sum(held["worlds"])), len(held["worlds"])]


def share_of(entry: dict, side: str | None = None) -> float | None:
    """The fraction of ``world_share``'s worlds an entry holds in at its own height, or with
    ``side`` ("below", "above") its pose carried ``SIDE_CM`` that way (``side_shares``):
    None where not measured."""
    k_n = entry.get("worlds_holding") if side is None else (
        entry.get("side_shares") or {}).get(side)
    return None if not k_n else k_n[0] / k_n[1]


def below_floor(entry: dict) -> bool:
    """Does ``entry`` hold a level in its checks but, measured, in fewer than ``SHARE_FLOOR``
    of its ``world_share``'s single worlds at its own height? Such a level is not one to hand
    a user: ``atlas_entry.better`` ranks the entry behind every entry that is not below the
    floor."""
    share = share_of(entry)
    return entry["verified_levels"] > 0 and share is not None and share < SHARE_FLOOR - 1e-9


def floor_words(entry: dict) -> str:
    """Why a ``below_floor`` entry is not kept, in words."""
    k, n = entry["worlds_holding"]
    return (f"not kept: it holds its level in {k} of {n} single worlds, fewer than "
            f"{SHARE_FLOOR:.0%} of them")


def band_share(entry: dict) -> float | None:
    """The fraction of worlds an entry holds in over its own height and its measured
    ``side_shares`` pooled (what a start for the heights around it is worth; None: its own
    share not measured)."""
    parts = [entry.get("worlds_holding")] + list((entry.get("side_shares") or {}).values())
    if not parts[0]:
        return None
    parts = [p for p in parts if p]
    return sum(k for k, _ in parts) / sum(n for _, n in parts)


# How far an entry's ``side_shares`` carry its pose from its height [cm]: half the ball's
# quarter-centimetre spacing, the farthest a ball height is from its nearest entry. A pose
# that holds every world at its own height can still fail carried an eighth of a centimetre
# on (one carried on from a neighbour's height sits near the edge of what it holds).
SIDE_CM = 0.125


# The check numbers of a run's screens (``screened``): the k-th check's screen is number
# ``SCREEN_CHECK + k``, beyond the atlas's second check and world share, so a run never meets
# worlds any of its own checks or its atlas entry's measurements drew.
SCREEN_CHECK = 1 << 22


def screened(scene, config, genome, v: dict, seed: int, k: int,
             seat_height_cm: float | None = None, nthread: int | None = None) -> dict:
    """A run's check ``v`` of ``genome`` (the k-th, of a run with ``seed``) with its screen:
    where ``v`` holds every level and ``config.verify.screen_worlds`` > 0, the pose on that
    many fresh worlds besides the nominal one (check number ``SCREEN_CHECK + k``), each on its
    own, every level and the final hold (``verification.every_level_worlds``: one run). It
    passes at ``SHARE_FLOOR`` of them: ``v`` with ``screen`` ({"holding": [k, n]}). Below it,
    what the pose holds is what holds in every world of the screen (``verification.verify``
    of the same worlds, stopping at the first failure): its report, with ``screen``
    ({"holding", "below_floor": True, "check": what ``v`` held}), so the loop records, demotes
    and says that. Why: a pose holding a share p of single worlds passes a 17-world check
    p ** 17 of the time, so a search that stops at the first pose to pass hands on poses that
    fail one set-down in four (the ball's frontier, NOTES); the atlas holds its entries to the
    same floor (``below_floor``)."""
    from nao_mjx import scoring, verification

    levels, n_worlds = v["verified_levels"], config.verify.screen_worlds
    if n_worlds <= 0 or levels < config.fitness.num_levels:
        return v
    wide, key = share_worlds(config, seed, SCREEN_CHECK + k, n_worlds)
    worlds = verification.every_level_worlds(scene, wide, genome, key, seat_height_cm, nthread)
    held = [sum(worlds), len(worlds)]
    if held[0] >= SHARE_FLOOR * held[1] - 1e-9:
        return {**v, "screen": {"holding": held}}
    fitness = scoring.fitness_of_levels(levels, config.fitness.num_levels)
    report = verification.verify(scene, wide, genome, fitness, key,
                                 seat_height_cm=seat_height_cm, nthread=nthread,
                                 stop_at_first_failure=True)
    return {**report, "screen": {"holding": held, "below_floor": True,
                                 "check": {"verified_levels": levels,
                                           "held_out_worlds": v["held_out_worlds"]}}}
