"""One atlas entry: built from a finished search (``entry_of``), held to two MuJoCo C checks
(its run's and ``second_check``: ``recorded_checks``, ``combine_checks``; ``reverify`` under a
stricter protocol), the servo load that holds it at rest (``servo_load``), the independent
check's verdict (``independent_verdict``), its pose (``start_pose``), and the order of two
entries for one height (``better``, ``settled``). The atlas of entries: ``nao_mjx.atlas``."""

from __future__ import annotations

import math

import numpy as np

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
        # Filled in by recorded_checks (here for the order of atlas.json's fields).
        "verified_fitness": None, "verified_levels": None, "holds": None,
        "search_fitness": best["fitness"], "held_out_worlds": None, "symmetric": symmetric,
        "pose": results_lib.pose_table(joints),
        "naoqi": results_lib.naoqi_pose(joints),
        "evaluations": outcome.evaluations, "checks": outcome.record.checks,
        "stop_reason": outcome.reason, "seconds": round(seconds, 1), "seed": seed,
        "check": v["check"], "engine": engine,
        "versions": {"jax": jax.__version__, "mujoco": mujoco.__version__},
    }
    return recorded_checks(entry, scene, config, genome, v, second)


def reverify(entry: dict, config) -> dict:
    """``entry`` checked again under ``config`` (its fitness and verification settings: a
    protocol made stricter since the entry was found) on the same held-out worlds as before
    (its run's check and ``second_check``), with the independent check's verdict again."""
    from nao_mjx import scene as scene_lib
    from nao_mjx import verification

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


def better(a: dict | None, b: dict) -> bool:
    """Is entry ``b`` better than ``a``: more levels held everywhere, then (the same level)
    not seen to fall in the independent check, then the lower sustained servo load, then
    symmetric."""
    if a is None:
        return True
    if b["verified_levels"] != a["verified_levels"]:
        return b["verified_levels"] > a["verified_levels"]
    fell_a, fell_b = (str(e.get("independent_check") or "").startswith("fell") for e in (a, b))
    if fell_a != fell_b:  # one seen to fall outside the project's protocol
        return fell_a
    la, lb = a["servo_load_max"] or math.inf, b["servo_load_max"] or math.inf
    if abs(la - lb) > 1e-9:
        return lb < la
    return b["symmetric"] and not a["symmetric"]


def start_pose(entry: dict) -> np.ndarray:
    """The genome ``f32[22]`` of an entry (to continue from)."""
    from nao_mjx import results as results_lib

    return results_lib.genome_of_pose_table(entry["pose"])


def independent_verdict(entry: dict) -> str | None:
    """``nao_mjx.independent``'s verdict on an F = 1 entry ("seated at rest" or "fell at
    level N"), None below F = 1."""
    from nao_mjx import independent

    return independent.vouch(entry["object"], entry["height_cm"], entry["pose"],
                             entry["verified_fitness"])


def settled(entry: dict) -> bool:
    """An entry no further try can better: F = 1 and seated in the independent check."""
    return (entry["verified_fitness"] >= 1.0 - 1e-6
            and not str(entry.get("independent_check") or "").startswith("fell"))
