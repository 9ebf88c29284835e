"""Contact models other than the protocol's: what an entry's pose holds when its run's check
runs again on MuJoCo's elliptic friction cone, or with MuJoCo's noslip solver
(``check_under``, ``annotate``), and how two entries of one level compare on that
(``standing``). A sensitivity test of the pose, never a check: an entry's
``verified_fitness`` is what the protocol's checks hold (the pyramidal cone without noslip,
which both engines run; MJX-JAX has no noslip solver). README, "Other contact models"."""

from __future__ import annotations

from typing import NamedTuple

# An entry's key: what its pose holds under each model of ``MODELS`` (name -> F), written by
# ``annotate`` (the atlas, for every entry it builds) and ``benchmarks/noslip_checks.py
# --annotate``; read by ``standing`` and the CLI's note (``atlas_notes.contact_note``).
OTHER_MODELS = "other_contact_models"


class Model(NamedTuple):
    """One contact model: MuJoCo's friction cone, solver iterations (and as many line-search
    ones; None: the protocol's) and noslip iterations."""

    cone: str | None = None  # None: the protocol's (pyramidal)
    iterations: int | None = None
    noslip: int = 0


def model_name(noslip: int, cone: str | None = None) -> str:
    """A model's name, the key of its F in an entry: ``noslip20``, ``elliptic``,
    ``elliptic_noslip20``; ``protocol`` for neither."""
    return "_".join(filter(None, (cone, f"noslip{noslip}" if noslip else None))) or "protocol"


# The models every entry is annotated with. The elliptic cone at the protocol's 4 solver
# iterations went unstable in some worlds of a screen (NOTES, "The ball's frontier"), so 100;
# noslip at 20 iterations, the first screen's (NOTES, "Minutes at rest").
MODELS = {model_name(m.noslip, m.cone): m
          for m in (Model(cone="elliptic", iterations=100), Model(noslip=20))}


def check_under(entry: dict, base, model: Model) -> dict:
    """The entry's run's check (its seed and check number, placement and seat height) under
    ``model``, in MuJoCo C: ``verification.verify``'s report, with ``world_holds`` at the
    entry's levels (which worlds, each on its own, hold them)."""
    from nao_mjx import placement, verification
    from nao_mjx import config as config_lib
    from nao_mjx import results as results_lib
    from nao_mjx import scene as scene_lib

    cfg = placement.with_placement(base, placement.of(entry))  # where it was set down
    physics = {"cone": model.cone} if model.cone else {}
    if model.iterations:
        physics.update(iterations=model.iterations, ls_iterations=model.iterations)
    cfg = config_lib.merge(cfg, {"physics": physics}) if physics else cfg
    scene = scene_lib.build_scene(entry["object"], entry["height_cm"], physics=cfg.physics,
                                  config=cfg.scene)
    scene.c_model.opt.noslip_iterations = model.noslip  # the C engine's worlds copy the model
    return verification.verify(scene, cfg, results_lib.genome_of_pose_table(entry["pose"]),
                               entry["verified_fitness"],
                               verification.verification_key(entry["seed"], entry["check"]),
                               seat_height_cm=entry["discovered_height_cm"],
                               world_levels=entry["verified_levels"])


def annotate(entry: dict, base, models: dict = MODELS) -> dict:
    """``entry`` with its F under each of ``models`` (``OTHER_MODELS``; an entry that holds
    no level has nothing to lose: returned as it is)."""
    if entry["verified_levels"] <= 0:
        return entry
    held = {name: round(float(check_under(entry, base, m)["verified_fitness"]), 1)
            for name, m in models.items()}
    return {**entry, OTHER_MODELS: {**(entry.get(OTHER_MODELS) or {}), **held}}


def standing(entry: dict, names) -> tuple | None:
    """How well ``entry`` holds its level under the models ``names``: (how many of them hold
    it, the sum of their F), larger is better; None where it records any of them not."""
    other = entry.get(OTHER_MODELS) or {}
    if not names or any(n not in other for n in names):
        return None
    level = entry["verified_fitness"]
    return (sum(other[n] >= level - 1e-6 for n in names), round(sum(other[n] for n in names), 4))


def holds_under_all(entry: dict) -> bool:
    """Does ``entry`` hold its level under every model it records (True where it records
    none)?"""
    other = entry.get(OTHER_MODELS) or {}
    return all(f >= entry["verified_fitness"] - 1e-6 for f in other.values())
