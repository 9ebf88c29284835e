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
    ("[physics]\ntimestep_s = -1.0\n", "must be > 0"),
    ("[physics]\nsolver = 'PGS'\n", "must be one of"),
    ("[physics\n", "malformed TOML"),
])
def test_bad_config_raises(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(config_lib.ConfigError, match=message):
        config_lib.load_toml(path)


def test_missing_file():
    with pytest.raises(config_lib.ConfigError, match="not found"):
        config_lib.load_toml("/nonexistent/x.toml")


def test_lazy_import_surface():
    import nao_mjx
    from nao_mjx.fitness import make_fitness_fn

    assert nao_mjx.make_fitness_fn is make_fitness_fn
    assert "make_fitness_fn" in nao_mjx.__all__


def test_presets_load_and_differ_in_sizes():
    paper = config_lib.load_preset("paper")
    assert (paper.ga.population_size, paper.ga.num_children, paper.ga.num_elites) == (12, 48, 2)
    gpu = config_lib.load_preset("gpu")
    assert gpu.ga.population_size >= 1024 and gpu.ga.num_children == 4 * gpu.ga.population_size
    cpu = config_lib.load_preset("cpu")
    assert cpu.ga.num_children < paper.ga.num_children
    assert config_lib.default_preset("cpu") == "cpu"
    assert config_lib.default_preset("gpu") == "gpu"
    with pytest.raises(config_lib.ConfigError, match="unknown preset"):
        config_lib.load_preset("huge")
