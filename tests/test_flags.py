"""The run's flags resolved into a ``RunSpec``: what each flag turns into, and the user's
mistakes as one-line ``UsageError``s."""

import json

import numpy as np
import pytest

from nao_mjx import flags
from nao_mjx import genome as genome_lib
from nao_mjx import results as results_lib


def _spec(*args):
    return flags.resolve(flags.build_parser().parse_args(list(args)), "cpu")


def test_a_start_from_another_height_is_carried_from_the_height_it_was_found_at(tmp_path):
    """``--start``: the earlier run's pose with the seat height it was found at, so that step 0
    re-solves its legs for this run's height (``start.carry``), as the atlas's starts are."""
    genome = genome_lib.posture_genome("Crouch")
    path = tmp_path / "result.json"
    path.write_text(json.dumps({
        "object": "ball", "true_height_cm": 17.5, "discovered_height_cm": 17.4539,
        "best_pose": results_lib.pose_table(np.asarray(genome_lib.genome_to_joints(genome)))}))
    spec = _spec("--object", "ball", "--height", "17.75", "--start", str(path))
    (start,) = spec.starts
    np.testing.assert_allclose(start.genome, genome, atol=1e-6)
    assert (start.seat_height_cm, start.height_cm) == (17.4539, 17.5)
    assert spec.started_from == f"{path} (17.5 cm)"
    with pytest.raises(flags.UsageError, match=r"^--start .*: a pose for ball, not for box$"):
        _spec("--object", "box", "--height", "17.75", "--start", str(path))
    with pytest.raises(flags.UsageError, match="^--start: .*cannot read"):
        _spec("--object", "ball", "--height", "15", "--start", str(tmp_path / "none.json"))
    with pytest.raises(flags.UsageError, match="continues CMA-ES"):
        _spec("--object", "ball", "--height", "15", "--start", str(path), "--strategy", "paper")


def test_config_files_layer_in_order_and_any_of_them_names_the_placement(tmp_path):
    """``--config A B`` (or ``--config A --config B``): B's keys over A's over the preset's;
    the run keeps the placement where any of the files names it (at 18 cm the atlas's entry
    is set down ahead of the ball's top: named, the centre holds); an empty path is an error."""
    centre, worlds = tmp_path / "centre.toml", tmp_path / "worlds.toml"
    centre.write_text("[fitness]\nseat_offset_x_m = 0.0\n[variation]\nnum_worlds = 6\n")
    worlds.write_text("[variation]\nnum_worlds = 8\n")
    assert _spec("--object", "ball", "--height", "18").config.fitness.seat_offset_x_m > 0
    for args in (("--config", str(centre), str(worlds)),
                 ("--config", str(centre), "--config", str(worlds))):
        spec = _spec("--object", "ball", "--height", "18", *args)
        assert spec.config.variation.num_worlds == 8
        assert spec.config.fitness.seat_offset_x_m == 0.0
        assert spec.starts and {s.seat_offset_x_m for s in spec.starts} == {0.0}
    spec = _spec("--object", "ball", "--height", "18", "--config", str(worlds), str(centre))
    assert spec.config.variation.num_worlds == 6
    with pytest.raises(flags.UsageError, match="an empty path names no file"):
        _spec("--object", "ball", "--height", "15", "--config", str(centre), "")


def test_a_run_is_set_down_where_its_starting_pose_was(tmp_path):
    """``--init atlas``: where the atlas's entry at the height was found with its hips ahead of
    the ball's top, the run is set down there too (its checks, its result); a ``--config``
    that names the placement keeps it and is offered only entries of that placement;
    ``--start`` takes its result's placement."""
    from nao_mjx import atlas, placement

    entry = atlas.nearest(atlas.load_atlas(), "ball", 18.0, atlas.SAME_HEIGHT_CM)
    ahead = placement.of(entry)
    assert ahead > 0 and entry["verified_fitness"] == 1.0
    spec = _spec("--object", "ball", "--height", "18")
    assert spec.config.fitness.seat_offset_x_m == ahead
    assert spec.starts[0].height_cm == 18.0  # then its neighbours set down there too
    assert {s.seat_offset_x_m for s in spec.starts} == {ahead}
    over = tmp_path / "over.toml"
    over.write_text("[fitness]\nseat_offset_x_m = 0.0\n")
    spec = _spec("--object", "ball", "--height", "18", "--config", str(over))
    assert spec.config.fitness.seat_offset_x_m == 0.0
    assert spec.starts and {s.seat_offset_x_m for s in spec.starts} == {0.0}
    assert _spec("--object", "box", "--height", "15").config.fitness.seat_offset_x_m == 0.0
    path = tmp_path / "result.json"
    path.write_text(json.dumps({
        "object": "ball", "true_height_cm": 18.0, "discovered_height_cm": 17.9525,
        placement.KEY: 0.015, "best_pose": entry["pose"]}))
    spec = _spec("--object", "ball", "--height", "18", "--start", str(path))
    assert spec.config.fitness.seat_offset_x_m == 0.015
    path.write_text(json.dumps({"object": "ball", placement.KEY: 1.0,
                                "best_pose": entry["pose"]}))
    with pytest.raises(flags.UsageError, match="seat_offset_x_m"):
        _spec("--object", "ball", "--height", "18", "--start", str(path))
