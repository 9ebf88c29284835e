"""Checkpoints of the search state: exact round trip, the latest kept, another run's or a
damaged checkpoint refused with a CheckpointError (never a silent fresh start), unfinished
saves removed."""

import jax
import numpy as np
import pytest

from nao_mjx.checkpoint import Checkpointer, CheckpointError
from nao_mjx.config import GAConfig
from nao_mjx.search import make_search

META = {"object": "box", "true_height_cm": 15.0, "seed": 0, "engine": "c"}


def _fitness(genomes, key):
    """A cheap fitness with per-level survival, as the real one reports it (orbax refuses
    the zero-size ``best_survived`` of a fitness without levels: NOTES.md)."""
    del key
    f = 1.0 / (1.0 + jax.numpy.sum(genomes ** 2, axis=-1))
    return f, {"progress": f, "survived": f[:, None] > jax.numpy.array([0.1, 0.2])}


@pytest.fixture(scope="module")
def states():
    search = make_search(_fitness, GAConfig(strategy="cmaes", population_size=4,
                                            sample_factor=2, generations=5), 0.785)
    first = search.init(jax.random.PRNGKey(0))
    second, _ = search.step(first)
    return search, first, second


def _template(search):
    return jax.tree.map(lambda a: np.zeros(a.shape, a.dtype),
                        jax.eval_shape(search.init, jax.random.PRNGKey(0)))


def _equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_round_trip_is_exact_and_the_latest_is_restored(states, tmp_path):
    search, first, second = states
    ckpt = Checkpointer(tmp_path / "checkpoints", META)
    assert ckpt.save(first) == 1 and ckpt.save(second) == 2
    ckpt.close()
    again = Checkpointer(tmp_path / "checkpoints", META)
    again.check_meta()
    restored, record = again.restore(_template(search))
    _equal(restored, second)
    assert record is None  # saved without a loop record
    again.close()


def test_another_runs_or_no_checkpoint_is_refused(states, tmp_path):
    search, first, _ = states
    with pytest.raises(CheckpointError, match="no checkpoint"):
        Checkpointer(tmp_path / "empty", META).check_meta()
    ckpt = Checkpointer(tmp_path / "checkpoints", META)
    ckpt.save(first)
    ckpt.close()
    with pytest.raises(CheckpointError, match="seed: checkpoint 0, this run 1"):
        Checkpointer(tmp_path / "checkpoints", {**META, "seed": 1}).check_meta()


def test_a_damaged_state_is_refused(states, tmp_path):
    search, first, _ = states
    ckpt = Checkpointer(tmp_path / "checkpoints", META)
    ckpt.save(first)
    ckpt.close()
    for f in (tmp_path / "checkpoints").rglob("*"):
        if f.is_file() and "state" in f.parts and f.stat().st_size > 0:
            f.write_bytes(b"\0" * f.stat().st_size)  # zeroed data files
    with pytest.raises(CheckpointError, match="damaged"):
        Checkpointer(tmp_path / "checkpoints", META).restore(_template(search))


def test_an_unfinished_save_is_removed(tmp_path):
    ckpt = Checkpointer(tmp_path / "checkpoints", META)
    unfinished = ckpt.directory / "3.orbax-checkpoint-tmp-1234"
    (unfinished / "state").mkdir(parents=True)
    ckpt.drop_unfinished(quiet_s=0.05)
    assert not unfinished.exists()


def test_a_flipped_byte_in_the_state_is_damage_before_any_work(states, tmp_path):
    """One byte changed inside the saved state (here: the CMA-ES distribution) no longer
    matches the checkpoint's digest: ``check_meta`` (the CLI calls it before discovery) and
    ``restore`` both refuse it; the untouched checkpoint passes."""
    search, first, _ = states
    ckpt = Checkpointer(tmp_path / "checkpoints", META)
    ckpt.save(first)
    ckpt.close()
    Checkpointer(tmp_path / "checkpoints", META).check_meta()  # intact: fine
    # The digest covers every array: change one value of the saved state in place.
    from nao_mjx.checkpoint import digest

    state = first._asdict()
    changed = jax.tree.map(np.asarray, state)
    es = changed["extra"]["es"]  # evosax's own CMA-ES state
    flipped = np.array(es.mean, copy=True)
    flipped.reshape(-1).view(np.uint8)[0] ^= 1
    changed["extra"] = {**changed["extra"], "es": es.replace(mean=flipped)}
    assert digest(changed) != digest(state)
    # Write the changed state under the old digest: what a flipped byte on disk amounts to.
    import orbax.checkpoint as ocp

    mgr = ocp.CheckpointManager((tmp_path / "checkpoints").resolve(),
                                item_names=("state", "meta", "loop", "digest"))
    mgr.save(7, args=ocp.args.Composite(
        state=ocp.args.StandardSave(changed), meta=ocp.args.JsonSave(ckpt.meta),
        digest=ocp.args.JsonSave({"sha256": digest(state)})))
    mgr.wait_until_finished()
    mgr.close()
    with pytest.raises(CheckpointError, match="checkpoint 7 .* damaged .*checksum"):
        Checkpointer(tmp_path / "checkpoints", META).check_meta()
    with pytest.raises(CheckpointError, match="damaged"):
        Checkpointer(tmp_path / "checkpoints", META).restore(_template(search))


def test_a_changed_digit_in_the_loop_record_is_damage_before_any_work(states, tmp_path):
    """The loop record (the best checked pose, its verified F) is in the digest too: one digit
    changed in its JSON on disk is damage (``check_meta`` and ``restore``), not a resumed run
    with another verified pose; the intact record reads back equal."""
    from nao_mjx.loop import Record

    search, first, _ = states
    record = Record(checks=2, rejected=1,
                    best={"genome": [0.25] * 22, "fitness": 0.8,
                          "verification": {"verified_fitness": 0.6}})
    ckpt = Checkpointer(tmp_path / "checkpoints", META)
    ckpt.save(first, record)
    ckpt.close()
    again = Checkpointer(tmp_path / "checkpoints", META)
    again.check_meta()
    _, saved = again.restore(_template(search))
    assert Record.from_json(saved).best["verification"]["verified_fitness"] == 0.6
    again.close()
    files = [f for f in (tmp_path / "checkpoints").rglob("metadata") if "loop" in f.parts]
    assert len(files) == 1
    text = files[0].read_text()
    assert '0.6' in text
    files[0].write_text(text.replace("0.6", "1.0"))  # still valid JSON: F 0.6 -> 1.0
    with pytest.raises(CheckpointError, match="loop record does not match its checksum"):
        Checkpointer(tmp_path / "checkpoints", META).check_meta()
    with pytest.raises(CheckpointError, match="loop record does not match"):
        Checkpointer(tmp_path / "checkpoints", META).restore(_template(search))
