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


def test_resume_of_a_finished_run_without_checkpoints_says_so(tmp_path):
    """A run that ended at step 0 (its starting pose held) saved no search state: --resume
    says the run finished and names the way out."""
    rundir.claim(tmp_path, resume=False, overwrite=False).release()
    (tmp_path / "result.json").write_text("{}")
    with pytest.raises(rundir.RunDirError, match="finished .* no checkpoint.*--overwrite"):
        rundir.claim(tmp_path, resume=True, overwrite=False)


@pytest.mark.parametrize("name", [rundir.MARKER, rundir.LOCK, "result.json", "checkpoints"])
def test_never_writes_through_a_symbolic_link(tmp_path, name):
    """A link where one of our files would be (the marker, the lock, a result, the
    checkpoints) is refused, and what it points to stays untouched."""
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "run"
    out.mkdir()
    if name != rundir.MARKER:
        (out / rundir.MARKER).write_text("{}")  # an existing run folder
    (out / name).symlink_to(victim)
    for resume, overwrite in ((False, False), (False, True), (True, False)):
        with pytest.raises(rundir.RunDirError, match="symbolic link|no checkpoint"):
            rundir.claim(out, resume=resume, overwrite=overwrite)
    assert victim.read_text() == "precious"


def test_a_run_inside_another_runs_folder_is_refused(tmp_path):
    outer = rundir.claim(tmp_path / "A", resume=False, overwrite=False)
    outer.release()
    for inner in (tmp_path / "A" / "checkpoints" / "9", tmp_path / "A" / "B"):
        with pytest.raises(rundir.RunDirError, match="lies inside the nao_mjx run folder"):
            rundir.claim(inner, resume=False, overwrite=False)
        assert not inner.exists()


@pytest.mark.parametrize("make", ["long", "loop"])
def test_unusable_paths_are_one_error(tmp_path, make):
    if make == "long":
        path = tmp_path / ("x" * 300)
    else:
        path = tmp_path / "loop"
        path.symlink_to(path)
    with pytest.raises(rundir.RunDirError, match="cannot use --out|is a file|symbolic"):
        rundir.claim(path, resume=False, overwrite=False)


def test_one_of_our_names_as_a_folder_is_refused_untouched(tmp_path):
    (tmp_path / rundir.MARKER).write_text("{}")
    (tmp_path / "result.json").mkdir()
    (tmp_path / "result.json" / "mine.txt").write_text("mine")
    with pytest.raises(rundir.RunDirError, match="result.json is not a file"):
        rundir.claim(tmp_path, resume=False, overwrite=True)
    assert (tmp_path / "result.json" / "mine.txt").read_text() == "mine"


def test_claiming_removes_results_a_killed_run_left_half_written(tmp_path):
    run = rundir.claim(tmp_path, resume=False, overwrite=False)
    (tmp_path / "checkpoints" / "3").mkdir(parents=True)
    (tmp_path / ".writing-x1y2").mkdir()  # SIGKILL while results.write_results ran
    run.release()
    rundir.claim(tmp_path, resume=True, overwrite=False).release()
    assert not list(tmp_path.glob(".writing-*")) and (tmp_path / "checkpoints" / "3").is_dir()
