"""Settings as frozen dataclasses; TOML files in ``configs/`` override the defaults in code.

Unknown keys are errors (a typo must never silently fall back to a default). Units are in the
field names. Later issues add their sections (fitness, GA) here.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from pathlib import Path


class ConfigError(ValueError):
    """A config file or override that does not fit the schema."""


def _check_positive(obj, names):
    for name in names:
        if not getattr(obj, name) > 0:
            raise ConfigError(f"{type(obj).__name__}.{name} must be > 0, got "
                              f"{getattr(obj, name)!r}")


def _check_choice(obj, name, choices):
    if getattr(obj, name) not in choices:
        raise ConfigError(f"{type(obj).__name__}.{name} must be one of {', '.join(choices)}; "
                          f"got {getattr(obj, name)!r}")


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Simulation settings shared by MuJoCo C and MJX (see NOTES.md, "Solver settings")."""

    timestep_s: float = 0.004
    integrator: str = "implicitfast"  # position servos with kv: damping handled implicitly
    solver: str = "Newton"
    iterations: int = 4
    ls_iterations: int = 8
    cone: str = "pyramidal"
    impl: str = "jax"  # MJX backend; 'warp' needs warp-lang, not available here

    def __post_init__(self):
        _check_positive(self, ("timestep_s", "iterations", "ls_iterations"))
        _check_choice(self, "integrator", ("euler", "implicitfast", "implicit", "RK4"))
        _check_choice(self, "solver", ("Newton", "CG"))
        _check_choice(self, "cone", ("pyramidal", "elliptic"))
        _check_choice(self, "impl", ("jax", "warp"))


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """The floor and the objects (see NOTES.md, "Scene")."""

    box_depth_m: float = 0.12  # along the robot's forward axis when seated
    box_width_m: float = 0.30
    ball_mass_kg: float = 1.0
    ball_damping: float = 0.01  # N s/m and N m s/rad on the ball's free joint: rolling loss
    floor_friction: float = 1.0
    object_friction: float = 0.8

    def __post_init__(self):
        _check_positive(self, ("box_depth_m", "box_width_m", "ball_mass_kg", "floor_friction",
                               "object_friction"))
        if self.ball_damping < 0:
            raise ConfigError("scene.ball_damping must be >= 0")


@dataclasses.dataclass(frozen=True)
class Config:
    """Everything a run needs; one section per concept."""

    physics: PhysicsConfig = dataclasses.field(default_factory=PhysicsConfig)
    scene: SceneConfig = dataclasses.field(default_factory=SceneConfig)


def _coerce(value, hint, where: str):
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float, str, bool) and not isinstance(value, hint) or (
            hint in (int, float) and isinstance(value, bool)):
        raise ConfigError(f"{where} must be {hint.__name__}, got {value!r}")
    return value


def from_dict(cls, data: dict, where: str = ""):
    """Build dataclass ``cls`` from nested dicts; unknown keys raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'} must be a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown config key{'s' if len(unknown) > 1 else ''} "
                          f"{', '.join((where + '.' if where else '') + k for k in unknown)}; "
                          f"allowed: {', '.join(fields)}")
    kwargs = {}
    for name, value in data.items():
        hint, key = hints[name], f"{where}.{name}" if where else name
        if dataclasses.is_dataclass(hint):
            kwargs[name] = from_dict(hint, value, key)
        else:
            kwargs[name] = _coerce(value, hint, key)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where or 'config'}: {err}") from None


def merge(base, overrides: dict):
    """A copy of dataclass ``base`` with nested ``overrides`` applied (validated)."""
    data = dataclasses.asdict(base)

    def deep(dst, src):
        for k, v in src.items():
            if isinstance(v, dict) and isinstance(dst.get(k), dict):
                deep(dst[k], v)
            else:
                dst[k] = v
    deep(data, overrides)
    return from_dict(type(base), data)


def load_toml(path: str | Path, base: Config | None = None) -> Config:
    """Read a TOML file over ``base`` (defaults when None)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"malformed TOML in {path}: {err}") from None
    return merge(base or Config(), data)


def to_dict(config) -> dict:
    """Plain nested dict (for writing the resolved config next to results)."""
    return dataclasses.asdict(config)
