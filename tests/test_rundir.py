"""The run folder: ours to write, one run at a time, never a user's files destroyed."""

import pytest

from nao_mjx import rundir


def test_new_and_empty_folders_are_claimed_and_marked(tmp_path):
    for path in (tmp_path / "new" / "deep", tmp_path / "empty"):
        if path.name == "empty":
            path.mkdir()
        run = rundir.claim(path, resume=False, overwrite=False)
        assert (path / rundir.MARKER).exists() and (path / rundir.LOCK).exists()
        run.release(remove_if_unused=True)
        assert not path.exists() if run.created else not any(path.iterdir())


def test_a_users_folder_is_refused_untouched(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    for resume, overwrite in ((False, False), (False, True)):
        with pytest.raises(rundir.RunDirError, match="holds no nao_mjx run"):
            rundir.claim(tmp_path, resume=resume, overwrite=overwrite)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_one_run_at_a_time(tmp_path):
    first = rundir.claim(tmp_path / "run", resume=False, overwrite=False)
    with pytest.raises(rundir.RunDirError, match="another nao_mjx run"):
        rundir.claim(tmp_path / "run", resume=False, overwrite=True)
    first.release()
    rundir.claim(tmp_path / "run", resume=False, overwrite=False).release()


def test_overwrite_removes_only_what_a_run_writes(tmp_path):
    run = rundir.claim(tmp_path, resume=False, overwrite=False)
    (tmp_path / "result.json").write_text("{}")
    (tmp_path / "checkpoints" / "3").mkdir(parents=True)
    (tmp_path / ".writing-abc").mkdir()
    (tmp_path / "my_plot.png").write_text("mine")
    run.release()
    with pytest.raises(rundir.RunDirError, match="holds a run"):
        rundir.claim(tmp_path, resume=False, overwrite=False)
    rundir.claim(tmp_path, resume=False, overwrite=True).release()
    assert sorted(p.name for p in tmp_path.iterdir()) == [rundir.LOCK, rundir.MARKER,
                                                          "my_plot.png"]


def test_resume_needs_a_finished_checkpoint(tmp_path):
    rundir.claim(tmp_path, resume=False, overwrite=False).release()
    (tmp_path / "checkpoints" / "1.orbax-checkpoint-tmp-7").mkdir(parents=True)
    with pytest.raises(rundir.RunDirError, match="no checkpoint"):
        rundir.claim(tmp_path, resume=True, overwrite=False)
    rundir.claim(tmp_path, resume=False, overwrite=False).release()  # an unfinished save
    (tmp_path / "checkpoints" / "2").mkdir()
    rundir.claim(tmp_path, resume=True, overwrite=False).release()
    with pytest.raises(rundir.RunDirError, match="exclude each other"):
        rundir.inspect(tmp_path, resume=True, overwrite=True)
