"""Second poses at an entry's height (``nao_mjx.alternates``): which tries qualify, how they
rank, where step 0 offers them, and that the shipped ones hold what they state."""

import json

import numpy as np
import pytest

from nao_mjx import alternates, atlas, atlas_entry, atlas_files
from nao_mjx import config as config_lib


def _shipped(obj, h):
    return atlas.nearest(atlas.load_atlas(), obj, h, atlas.SAME_HEIGHT_CM)


def _try(entry, shift_rad=0.02, share=(49, 49), seated=True, load=None, **extra):
    """``entry``'s pose with every joint ``shift_rad`` off: another pose at its height."""
    pose = {name: {**j, "rad": j["rad"] + shift_rad} for name, j in entry["pose"].items()}
    return {**entry, "pose": pose, "worlds_holding": list(share),
            "independent_check": "seated at rest" if seated else "fell at level 5",
            "servo_load_max": entry["servo_load_max"] if load is None else load, **extra}


def test_a_try_qualifies_only_where_it_passes_every_check_an_entry_passes():
    kept = _shipped("ball", 16.0)
    assert alternates.qualifies(_try(kept), kept)
    assert not alternates.qualifies(kept, kept)  # the entry's own pose
    assert not alternates.qualifies(_try(kept, seated=False), kept)
    assert not alternates.qualifies(_try(kept, share=(43, 49)), kept)  # below the floor
    assert not alternates.qualifies({**_try(kept), "worlds_holding": None}, kept)
    assert not alternates.qualifies(_try(kept, verified_fitness=0.8, verified_levels=5), kept)
    assert not alternates.qualifies(_try(kept, seat_offset_x_m=0.03), kept)  # another placement
    assert not alternates.qualifies(_try(kept, height_cm=16.25), kept)
    assert not alternates.qualifies(_try(kept), None)
    assert not alternates.qualifies(_try(kept, limb_overlap_mm=4.874), kept)  # heels inside
    # Unmeasured (an atlas written before limbs were measured): as it was, apart.
    assert alternates.qualifies(_try(kept, limb_overlap_mm=None), kept)


def test_alternates_rank_by_the_atlas_ranking_each_pose_once_at_most_per_height():
    kept = _shipped("ball", 16.0)
    low, high, other = (_try(kept, 0.02, load=0.4), _try(kept, 0.04, load=0.1),
                        _try(kept, 0.06, load=0.2))
    ranked = alternates.ranked([low, high, _try(kept, 0.04, load=0.1), other], kept)
    assert alternates.PER_HEIGHT == 2
    assert [a["servo_load_max"] for a in ranked] == [0.1, 0.2]  # the lower load first
    elsewhere = _try(_shipped("ball", 15.0))
    merged = alternates.merged([elsewhere, low], kept, [high, None])
    assert merged[0] is elsewhere and [a["servo_load_max"] for a in merged[1:]] == [0.1, 0.4]


def test_step0_offers_the_alternates_after_the_entry_and_before_the_neighbours(tmp_path):
    data = json.loads(atlas.SHIPPED.read_text())
    kept = _shipped("ball", 16.0)
    second = _try(kept)
    path = tmp_path / "atlas.json"
    atlas_files.write_json(path, data["entries"], {
        **{k: v for k, v in data.items() if k != "entries"}, alternates.KEY: [second]})
    starts = atlas.starts_for("ball", 16.0, path)
    assert [s.height_cm for s in starts] == [16.0, 16.0, 15.75, 16.25]
    assert starts[1].source.startswith("atlas: ball 16 cm, second pose (verified F 1.0")
    assert np.array_equal(starts[1].genome, atlas.start_pose(second))
    assert len(atlas.starts_for("ball", 16.0, path, second_poses=False)) == 3
    assert [s.height_cm for s in atlas.starts_for("ball", 15.875, path)][:2] == [16.0, 15.75]


def test_the_shipped_alternates_pass_what_an_entry_passes():
    data = json.loads(atlas.SHIPPED.read_text())
    for a in data.get(alternates.KEY, []):
        kept = _shipped(a["object"], a["height_cm"])
        assert alternates.qualifies(a, kept), (a["object"], a["height_cm"])
        assert a["third_check_worlds"][0] >= 0.9 * a["third_check_worlds"][1]
        assert sorted(a["other_contact_models"])  # measured
        assert a["naoqi"] == atlas_files.naoqi_of(a)


@pytest.mark.parametrize("obj,height_cm", [("ball", 16.0)])
def test_a_shipped_alternate_holds_what_it_states_in_mujoco_c(obj, height_cm):
    """Its two checks re-run in MuJoCo C, as an entry's are (tests/test_atlas.py)."""
    from nao_mjx import verification
    from nao_mjx import scene as scene_lib

    data = json.loads(atlas.SHIPPED.read_text())
    (a,) = [a for a in data.get(alternates.KEY, []) if a["object"] == obj
            and abs(a["height_cm"] - height_cm) < 1e-6][:1] or [None]
    if a is None:
        pytest.fail(f"no shipped alternate at {obj} {height_cm} cm")
    cfg = atlas_entry.config_for(a, config_lib.from_dict(config_lib.Config, data["config"]))
    scene = scene_lib.build_scene(obj, height_cm, physics=cfg.physics, config=cfg.scene)
    genome = atlas.start_pose(a)
    v = verification.verify(scene, cfg, genome, a["search_fitness"],
                            verification.verification_key(a["seed"], a["check"]),
                            seat_height_cm=a["discovered_height_cm"])
    second = atlas_entry.second_check(scene, cfg, genome, a["search_fitness"], a["seed"],
                                      a["discovered_height_cm"])
    assert min(v["verified_levels"], second["verified_levels"]) == a["verified_levels"]
