"""Other contact models: an entry's run's check again on the elliptic cone and with noslip
(``annotate`` reproduces what the shipped atlas records), and how entries compare on it."""

import json

from nao_mjx import atlas, contact_models
from nao_mjx import config as config_lib


def test_annotate_reproduces_a_shipped_entrys_other_contact_models():
    data = json.loads(atlas.SHIPPED.read_text())
    base = config_lib.from_dict(config_lib.Config, data["config"])
    e = atlas.nearest(data["entries"], "box", 15.0, atlas.SAME_HEIGHT_CM)
    recorded = e[contact_models.OTHER_MODELS]
    bare = {k: v for k, v in e.items() if k != contact_models.OTHER_MODELS}
    again = contact_models.annotate(bare, base)
    assert again[contact_models.OTHER_MODELS] == recorded == {"elliptic": 1.0, "noslip20": 1.0}
    assert {k: v for k, v in again.items() if k != contact_models.OTHER_MODELS} == bare
    # An entry holding no level has nothing to lose: nothing is run.
    assert contact_models.annotate({"verified_levels": 0}, base) == {"verified_levels": 0}


def test_model_names_are_the_keys_an_entry_records():
    assert contact_models.model_name(0, "elliptic") == "elliptic"
    assert contact_models.model_name(20) == "noslip20"
    assert contact_models.model_name(20, "elliptic") == "elliptic_noslip20"
    assert contact_models.model_name(0) == "protocol"
    assert sorted(contact_models.MODELS) == ["elliptic", "noslip20"]


def _e(**other):
    return {"verified_fitness": 1.0, contact_models.OTHER_MODELS: other}


def test_standing_counts_the_models_that_hold_the_level_then_their_sum():
    names = ["elliptic", "noslip20"]
    assert contact_models.standing(_e(elliptic=1.0, noslip20=0.8), names) == (1, 1.8)
    assert contact_models.standing(_e(elliptic=1.0, noslip20=1.0), names) == (2, 2.0)
    assert contact_models.standing(_e(elliptic=1.0), names) is None  # one not recorded
    assert contact_models.standing(_e(elliptic=1.0), []) is None
    assert contact_models.holds_under_all(_e(elliptic=1.0, noslip20=1.0))
    assert not contact_models.holds_under_all(_e(elliptic=1.0, noslip20=0.8))
    assert contact_models.holds_under_all({"verified_fitness": 1.0})  # none recorded
