"""Config: defaults in code, TOML overrides, unknown keys and bad values are errors."""

from pathlib import Path

import pytest

from nao_mjx import config as config_lib

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_default_toml_equals_code_defaults():
    assert config_lib.load_toml(CONFIGS / "default.toml") == config_lib.Config()


def test_override_and_int_to_float(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[physics]\ntimestep_s = 0.002\niterations = 3\n[scene]\nball_mass_kg = 2\n")
    cfg = config_lib.load_toml(path)
    assert cfg.physics.timestep_s == 0.002 and cfg.physics.iterations == 3
    assert cfg.scene.ball_mass_kg == 2.0 and isinstance(cfg.scene.ball_mass_kg, float)


@pytest.mark.parametrize("text,message", [
    ("[physics]\ntimestep = 0.002\n", "unknown config key physics.timestep"),
    ("[physic]\n", "unknown config key physic"),
    ("[physics]\niterations = 'four'\n", "must be int"),
    ("[physics]\ntimestep_s = -1.0\n", "physics.timestep_s = -1.0 is outside 0.0005..0.01"),
    ("[physics]\nsolver = 'PGS'\n", "must be one of"),
    ("[physics\n", "malformed TOML"),
    ("[fitness]\nsettle_s = inf\n", "must be a finite number"),
    ("[discovery]\nduration_s = nan\n", "must be a finite number"),
    ("[ga]\npopulation_size = 1180591620717411303424\n", "out of range"),
    # Finite values that mean nothing (each would hang, exhaust memory or crash later):
    ("[physics]\ntimestep_s = 1e-300\n", "physics.timestep_s = 1e-300 is outside"),
    ("[discovery]\nduration_s = 1e300\n", "discovery.duration_s = 1e.300 is outside"),
    ("[ga]\ninit_oversample = 2147483647\n", "ga.init_oversample = 2147483647 is outside"),
    ("[fitness]\nsettle_s = 1e12\n", "fitness.settle_s = 1000000000000.0 is outside"),
    ("[ga]\ngenerations = 2147483647\n", "ga.generations = 2147483647 is outside"),
    ("[fitness]\nnum_levels = 2147483647\n", "fitness.num_levels = 2147483647 is outside"),
    ("[discovery]\npath_points = 2147483647\n", "discovery.path_points"),
    ("[verify]\nnum_worlds = 2147483647\n", "verify.num_worlds = 2147483647 is outside"),
    ("[scene]\nbox_width_m = 1e-300\n", "scene.box_width_m = 1e-300 is outside"),
    ("[variation]\nnum_worlds = 100000\n", "variation.num_worlds = 100000 is outside"),
    ("[ga]\ntime_budget_min = -1.0\n", "ga.time_budget_min = -1.0 is outside"),
    ("[ga]\nobjective = 'luck'\n", "must be one of"),
])
def test_bad_config_raises(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(config_lib.ConfigError, match=message):
        config_lib.load_toml(path)


def test_missing_file():
    with pytest.raises(config_lib.ConfigError, match="not found"):
        config_lib.load_toml("/nonexistent/x.toml")
    with pytest.raises(config_lib.ConfigError, match="cannot read config .*too long"):
        config_lib.load_toml("/tmp/" + "x" * 5000 + ".toml")


def test_lazy_import_surface():
    import nao_mjx
    from nao_mjx.fitness import make_fitness_fn

    assert nao_mjx.make_fitness_fn is make_fitness_fn
    assert "make_fitness_fn" in nao_mjx.__all__


def test_presets_load_and_differ_in_sizes():
    paper = config_lib.load_preset("paper")
    assert (paper.ga.population_size, paper.ga.num_children, paper.ga.num_elites) == (12, 48, 2)
    assert paper.ga.strategy == "paper"  # the faithful reproduction
    gpu = config_lib.load_preset("gpu")
    assert gpu.ga.num_children == 1024 and gpu.variation.num_worlds == 8
    cpu = config_lib.load_preset("cpu")
    assert cpu.ga.num_children == 48 and cpu.ga.time_budget_min == 2.5  # about 3 min in all
    assert cpu.ga.strategy == gpu.ga.strategy == "cmaes"  # measured best (NOTES.md, "Search")
    assert cpu.ga.symmetric and gpu.ga.symmetric and cpu.ga.objective == "margin"
    assert config_lib.default_preset("cpu") == "cpu"
    assert config_lib.default_preset("gpu") == "gpu"
    with pytest.raises(config_lib.ConfigError, match="unknown preset"):
        config_lib.load_preset("huge")


@pytest.mark.slow
def test_wheel_ships_the_presets(tmp_path):
    """A non-editable install (the built wheel in a fresh virtual environment, outside the
    source tree) loads every preset."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(root), "--no-deps", "-q", "-w",
                    str(tmp_path)], check=True, capture_output=True, timeout=600)
    (wheel,) = tmp_path.glob("nao_mjx-*.whl")
    subprocess.run([sys.executable, "-m", "venv", str(tmp_path / "venv")], check=True,
                   timeout=300)
    py = tmp_path / "venv" / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)],
                   check=True, capture_output=True, timeout=300)
    code = ("import nao_mjx, pathlib; from nao_mjx import config; "
            "assert 'site-packages' in nao_mjx.__file__; "
            "print([config.load_preset(p).ga.population_size for p in config.PRESETS])")
    out = subprocess.run([str(py), "-c", code], check=True, capture_output=True, text=True,
                         cwd=tmp_path, timeout=120)
    assert out.stdout.strip() == "[12, 12, 256]"


def test_config_files_must_be_small_utf8_regular_files(tmp_path):
    latin = tmp_path / "latin.toml"
    latin.write_bytes("[ga]\n# caf\xe9\n".encode("latin-1"))
    for path, message in ((tmp_path, "not a regular file"), (Path("/dev/zero"),
                                                             "not a regular file"),
                          (latin, "not UTF-8")):
        with pytest.raises(config_lib.ConfigError, match=message):
            config_lib.load_toml(path)
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * (config_lib.CONFIG_MAX_BYTES + 10) + "\n")
    with pytest.raises(config_lib.ConfigError, match="larger than"):
        config_lib.load_toml(big)


def test_changed_names_the_settings_that_differ_by_dotted_name():
    base = config_lib.to_dict(config_lib.Config())
    overrides = {"fitness": {"final_hold_s": 20.0}, "ga": {"strategy": "random"}}
    other = config_lib.to_dict(config_lib.merge(config_lib.Config(), overrides))
    assert config_lib.changed(base, other) == {"fitness.final_hold_s": 20.0,
                                               "ga.strategy": "random"}
    assert config_lib.changed(base, base) == {}
    assert config_lib.changed({}, {"seed": 1}) == {"seed": 1}
