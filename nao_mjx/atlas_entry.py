"""One atlas entry: built from a finished search (``entry_of``), held to two MuJoCo C checks
(its run's and ``second_check``: ``recorded_checks``, ``combine_checks``; ``reverify`` under a
stricter protocol), the servo load that holds it at rest (``servo_load``), the independent
check's verdict (``independent_verdict``), its pose (``start_pose``), and the order of two
entries for one height (``better``, ``settled``: by the checks, then its world shares,
``nao_mjx.shares``), and what it holds and came from in words (``checks_words``,
``found_from``). The atlas of entries: ``nao_mjx.atlas``."""

from __future__ import annotations

import math

import numpy as np

from nao_mjx import contact_models, placement, shares
from nao_mjx.record import same_pose
from nao_mjx.shares import band_share, below_floor

# The check number of an entry's second check (``second_check``): beyond any run's checks.
SECOND_CHECK = 1 << 20


def servo_load(scene, genome, qpos) -> dict:
    """Each servo's torque holding ``genome``'s pose at rest in state ``qpos`` (after the
    check's final hold: velocities zero), over its torque limit (0..1), by NAOqi name."""
    import mujoco

    from nao_mjx import genome as genome_lib
    from nao_mjx import nao

    m = scene.c_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(qpos, np.float64)
    joints = genome_lib.genome_to_joints(np.asarray(genome, np.float64))
    d.ctrl[:] = 0.0
    d.ctrl[:len(nao.ACTUATED_JOINTS)] = joints[scene.ids.actuator_joint]
    if scene.object == "box":
        d.ctrl[scene.ids.object_actuator] = d.qpos[scene.ids.object_qpos]
    mujoco.mj_forward(m, d)
    limit = m.actuator_forcerange[:len(nao.ACTUATED_JOINTS), 1]
    load = np.abs(d.actuator_force[:len(nao.ACTUATED_JOINTS)]) / limit
    return {name: round(float(x), 4) for name, x in zip(nao.ACTUATED_JOINTS, load)}


def second_check(scene, config, genome, fitness: float, seed: int,
                 seat_height_cm: float) -> dict:
    """The entry's second MuJoCo C check: the nominal world and ``verify.num_worlds`` more
    held-out worlds (check number ``SECOND_CHECK`` of the run's verification stream, which no
    search reaches). A shipped entry states what holds in both checks: a pose that passes its
    run's check can still fail a world in the next 16 (a search stops at the first pose that
    passes: the winner's curse once more), so each entry is held to 32 held-out worlds."""
    from nao_mjx import verification

    return verification.verify(scene, config, genome, fitness,
                               verification.verification_key(seed, SECOND_CHECK),
                               seat_height_cm=seat_height_cm)


def config_for(entry: dict, config):
    """``config`` with the entry's placement (where its hips were set down when it was found
    and checked: ``nao_mjx.placement``): what every later check of the entry runs under."""
    return placement.with_placement(config, placement.of(entry))


def with_share(entry: dict, config) -> dict:
    """``entry`` with its ``shares.world_share`` (``worlds_holding``), measured where it has
    none and it holds a level (an entry at F = 0 holds nothing to share: None)."""
    if "worlds_holding" in entry:
        return entry
    config = config_for(entry, config)
    share = None
    if entry["verified_levels"] > 0:
        from nao_mjx import scene as scene_lib

        scene = scene_lib.build_scene(entry["object"], entry["height_cm"],
                                      physics=config.physics, config=config.scene)
        share = shares.world_share(scene, config, start_pose(entry),
                                   entry["verified_levels"], entry["seed"],
                                   entry["discovered_height_cm"])
    return {**entry, "worlds_holding": share}


def side_shares(entry: dict, config) -> dict:
    """{"below": [k, n], "above": [k, n]}: the ``shares.world_share`` of the entry's pose
    carried ``shares.SIDE_CM`` below and above its height (the seat discovered there, as a run
    discovers it; ``start.carry``); None for a side outside the accepted heights or an entry
    that holds no level. What step 0 orders two equally near starts by (``atlas.neighbours``)."""
    from nao_mjx import discover, start
    from nao_mjx import scene as scene_lib

    config = config_for(entry, config)
    sides = {}
    for side, sign in (("below", -1.0), ("above", 1.0)):
        h = round(entry["height_cm"] + sign * shares.SIDE_CM, 4)
        lo, hi = scene_lib.HEIGHT_RANGE_CM
        if entry["verified_levels"] <= 0 or not lo <= h <= hi:
            sides[side] = None
            continue
        scene = scene_lib.build_scene(entry["object"], h, physics=config.physics,
                                      config=config.scene)
        seat = discover.discover_c(scene, config.discovery)[0].height_cm
        pose = start.Start(start_pose(entry), "", float(entry["discovered_height_cm"]))
        carried = start.carry(scene, [pose], seat)[0].genome
        sides[side] = shares.world_share(scene, config, carried, entry["verified_levels"],
                                         entry["seed"], seat)
    return sides


def combine_checks(entry: dict, first: dict, second: dict, obj: str, fitness_cfg) -> dict:
    """``entry`` with what holds in both checks: ``verified_fitness``/``verified_levels`` the
    lower of the two, ``holds`` the weaker check's words, each check's level kept."""
    from nao_mjx import summary

    weaker = second if second["verified_levels"] < first["verified_levels"] else first
    return {**entry, "verified_fitness": weaker["verified_fitness"],
            "verified_levels": weaker["verified_levels"],
            "holds": summary.holds_line(weaker, obj, fitness_cfg)
            + ("" if weaker is first else " (in its second check)"),
            "checks_held": {"run": [first["verified_fitness"], first["verified_levels"]],
                            "second": [second["verified_fitness"],
                                       second["verified_levels"]]},
            "held_out_worlds": first["held_out_worlds"] + second["held_out_worlds"]}


def recorded_checks(entry: dict, scene, config, genome, first: dict, second: dict) -> dict:
    """``entry`` with what its two MuJoCo C checks measured (``first``: the run's, ``second``:
    ``second_check``): margins, the servo load at rest after the first check's last survived
    level, and what holds in both (``combine_checks``)."""
    load = (servo_load(scene, genome, first["picture_qpos"])
            if first["picture_qpos"] is not None else None)
    entry = {**entry, "margin_nominal": first["nominal"]["margin"],
             "margin_held_out_min": (min(first["held_out_margin"])
                                     if first["held_out_margin"] else None),
             "servo_load": load, "servo_load_max": None if load is None else max(load.values())}
    return combine_checks(entry, first, second, scene.object, config.fitness)


def entry_of(scene, config, outcome, seed: int, engine: str, seconds: float,
             seat_height_cm: float) -> dict:
    """One atlas entry from a finished search (``loop.Outcome``) and its second check."""
    import jax
    import mujoco

    from nao_mjx import genome as genome_lib
    from nao_mjx import results as results_lib

    best = outcome.record.best
    v = best["verification"]
    genome = np.asarray(best["genome"], np.float32)
    second = second_check(scene, config, genome, best["fitness"], seed, seat_height_cm)
    joints = results_lib.best_pose_result(genome, (config.fitness.head_yaw_rad,
                                                   config.fitness.head_pitch_rad))
    symmetric = bool(np.allclose(genome_lib.mirror(genome), genome, atol=1e-5))
    entry = {
        "object": scene.object, "height_cm": scene.height_cm,
        placement.KEY: config.fitness.seat_offset_x_m,  # where it was set down: part of it
        # Filled in by recorded_checks (here for the order of atlas.json's fields).
        "verified_fitness": None, "verified_levels": None, "holds": None,
        "search_fitness": best["fitness"], "held_out_worlds": None, "symmetric": symmetric,
        "pose": results_lib.pose_table(joints),
        "naoqi": results_lib.naoqi_pose(joints, placement=placement.words(
            scene.object, config.fitness.seat_offset_x_m)),
        "evaluations": outcome.evaluations, "checks": outcome.record.checks,
        "stop_reason": outcome.reason, "seconds": round(seconds, 1), "seed": seed,
        "check": v["check"], "engine": engine,
        "versions": {"jax": jax.__version__, "mujoco": mujoco.__version__},
    }
    return recorded_checks(entry, scene, config, genome, v, second)


# What an entry holds beyond its two checks, measured under the protocol it was checked with:
# its world shares (``with_share``, ``side_shares``) and its run's check under the other
# contact models (``contact_models.annotate``). A check under another protocol (``reverify``)
# drops them; ``atlas --resume --measure-only`` measures them again.
SHARE_KEYS = ("worlds_holding", "side_shares", contact_models.OTHER_MODELS)


def reverify(entry: dict, config) -> dict:
    """``entry`` checked again under ``config`` (its fitness and verification settings: a
    protocol made stricter since the entry was found) on the same held-out worlds as before
    (its run's check and ``second_check``), with the independent check's verdict again, and
    without its world shares and other contact models (``SHARE_KEYS``: they held under the old
    settings; ``atlas --resume --measure-only`` measures them again)."""
    from nao_mjx import scene as scene_lib
    from nao_mjx import verification

    entry = {k: v for k, v in entry.items() if k not in SHARE_KEYS}
    config = config_for(entry, config)

    scene = scene_lib.build_scene(entry["object"], entry["height_cm"], physics=config.physics,
                                  config=config.scene)
    genome = start_pose(entry)
    seat = entry["discovered_height_cm"]
    first = verification.verify(scene, config, genome, entry["search_fitness"],
                                verification.verification_key(entry["seed"], entry["check"]),
                                seat_height_cm=seat)
    second = second_check(scene, config, genome, entry["search_fitness"], entry["seed"], seat)
    checked = recorded_checks(entry, scene, config, genome, first, second)
    checked["independent_check"] = independent_verdict(checked)
    return checked


def limb_overlap_mm(entry: dict, config) -> float:
    """``c_placement.limb_overlap_mm`` of ``entry``'s pose at its height and seat [mm]."""
    from nao_mjx import c_placement
    from nao_mjx import scene as scene_lib

    config = config_for(entry, config)
    scene = scene_lib.build_scene(entry["object"], entry["height_cm"], physics=config.physics,
                                  config=config.scene)
    return c_placement.limb_overlap_mm(scene, start_pose(entry), config.fitness,
                                       entry["discovered_height_cm"])


def limbs_overlap(entry: dict) -> bool:
    """Does ``entry``'s pose, measured (``limb_overlap_mm``), put two limbs inside each other?
    Not a pose to hand a robot: ``better`` ranks it behind any entry whose limbs are apart,
    and ``alternates.qualifies`` keeps none. Unmeasured: False."""
    return (entry.get("limb_overlap_mm") or 0.0) > 0.0


def better(a: dict | None, b: dict) -> bool:
    """Is entry ``b`` better than ``a``: not ``below_floor`` (a level held in its checks but,
    measured, in fewer than ``SHARE_FLOOR`` of single worlds ranks behind any entry that is
    not, even one holding nothing), then limbs apart (``limbs_overlap`` ranks behind, alike),
    then more levels held everywhere, then (the same level)
    not seen to fall in the independent check, then (where both record them) holding that
    level under more of the other contact models (``contact_models.standing``: a pose whose
    level does not hang on MuJoCo's pyramidal cone is likelier to hold on a real seat), then
    (where both are measured) the larger share of single worlds holding that level at its
    height and carried ``SIDE_CM`` either way (``band_share``: a pose that holds in every
    world is a surer claim and a surer start for the heights around it), then the lower
    sustained servo load, then symmetric."""
    if a is None:
        return True
    floor_a, floor_b = below_floor(a), below_floor(b)
    if floor_a != floor_b:
        return floor_a
    over_a, over_b = limbs_overlap(a), limbs_overlap(b)
    if over_a != over_b:
        return over_a
    if b["verified_levels"] != a["verified_levels"]:
        return b["verified_levels"] > a["verified_levels"]
    fell_a, fell_b = (str(e.get("independent_check") or "").startswith("fell") for e in (a, b))
    if fell_a != fell_b:  # one seen to fall outside the project's protocol
        return fell_a
    names = sorted(set(a.get(contact_models.OTHER_MODELS) or {})
                   & set(b.get(contact_models.OTHER_MODELS) or {}))
    ca, cb = contact_models.standing(a, names), contact_models.standing(b, names)
    if ca is not None and cb is not None and ca != cb:
        return cb > ca
    sa, sb = band_share(a), band_share(b)
    if sa is not None and sb is not None and abs(sa - sb) > 1e-9:
        return sb > sa
    la, lb = a["servo_load_max"] or math.inf, b["servo_load_max"] or math.inf
    if abs(la - lb) > 1e-9:
        return lb < la
    return b["symmetric"] and not a["symmetric"]


def improvable(entry: dict, below: float) -> bool:
    """Does ``atlas --improve-below below`` search again for ``entry``: it holds less than
    ``below``, is ``below_floor`` or ``limbs_overlap``, was seen to fall in the independent
    check, or holds F = 1 but not under every other contact model it records or not in every
    world of its world shares (``band_share``)."""
    if entry["verified_fitness"] < below - 1e-6 or below_floor(entry) or limbs_overlap(entry):
        return True
    return str(entry.get("independent_check") or "").startswith("fell") or (
        holds_every_level(entry) and not settled(entry))


def found_from(entry: dict) -> str:
    """Where a try's pose came from, in words, for its line: the start itself (step 0 held
    it: no evaluations), the start its search went on from, or nothing (random poses)."""
    source = entry.get("started_from")
    if not source:
        return ""
    return (f", the starting pose {source} itself" if entry.get("evaluations") == 0
            else f", searched on from {source}")


def checks_words(entry: dict) -> str:
    """An entry's checks in words: "verified F 0.8 (run's check F 1.0, second check F 0.8;
    under elliptic F 0.6, noslip20 F 0.8)"."""
    held = entry.get("checks_held") or {}
    each = [f"{name} F {held[key][0]:.1f}" for key, name in (("run", "run's check"),
                                                             ("second", "second check"))
            if key in held]
    other = entry.get(contact_models.OTHER_MODELS) or {}
    words = ", ".join(each) + ("; under " if each and other else "under " if other else "")
    words += ", ".join(f"{name} F {f:.1f}" for name, f in sorted(other.items()))
    return f"verified F {entry['verified_fitness']:.1f}" + (f" ({words})" if words else "")


def holds_every_level(entry: dict) -> bool:
    """Does ``entry`` (or a check's report: anything with ``verified_fitness``) hold F = 1,
    every level in every world of its checks? The fitness is a float32 level fraction, so
    within 1e-6."""
    return entry["verified_fitness"] >= 1.0 - 1e-6


def checked_before(entry: dict, tried: list) -> bool:
    """Is ``entry``'s pose one of ``tried`` (entries of its height already checked; None
    skipped)? Such a search result (a start carried back to where it came from, verified at
    step 0) is not kept over them: a pose holds what its worst check held, and checking one
    pose on fresh worlds until a check passes is the winner's curse once more."""
    genome, offset = start_pose(entry), placement.of(entry)
    return any(e is not None and is_pose_of(e, genome, offset) for e in tried)


def is_pose_of(entry: dict, genome, offset_m: float) -> bool:
    """Is ``genome`` (f32[22] rad), set down ``offset_m`` [m] ahead, ``entry``'s pose
    (``same_pose``, the same placement)?"""
    return placement.of(entry) == offset_m and same_pose(start_pose(entry), genome)


def start_pose(entry: dict) -> np.ndarray:
    """The genome ``f32[22]`` of an entry (to continue from)."""
    from nao_mjx import results as results_lib

    return results_lib.genome_of_pose_table(entry["pose"])


def independent_verdict(entry: dict) -> str | None:
    """``nao_mjx.independent``'s verdict on an F = 1 entry ("seated at rest" or "fell at
    level N"), None below F = 1."""
    from nao_mjx import independent

    return independent.vouch(entry["object"], entry["height_cm"], entry["pose"],
                             entry["verified_fitness"], placement.of(entry))


def settled(entry: dict) -> bool:
    """An entry no further try can better: F = 1, seated in the independent check, its limbs
    apart and, where measured, holding under every other contact model it records and in
    every world of its ``band_share``."""
    share = band_share(entry)
    return (holds_every_level(entry) and not limbs_overlap(entry)
            and not str(entry.get("independent_check") or "").startswith("fell")
            and contact_models.holds_under_all(entry)
            and (share is None or share >= 1.0 - 1e-9))
