"""Settings: the whole ``Config`` (one frozen dataclass per section, defined and checked in
``nao_mjx.config_sections``: physics, scene, fitness, variation, verify, discovery, ga) and its
TOML files: ``configs/`` and the packaged presets override the defaults in code, then a user's
file, then the CLI's flags (``merge``).

Unknown keys are errors (a typo must never silently fall back to a default). Units are in the
field names.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from pathlib import Path


from nao_mjx.config_sections import (OBJECTIVES, STRATEGIES, ConfigError,  # noqa: F401
                                     DiscoveryConfig, FitnessConfig, GAConfig, PhysicsConfig,
                                     SceneConfig, VariationConfig, VerifyConfig)


@dataclasses.dataclass(frozen=True)
class Config:
    """Everything a run needs; one section per concept."""

    physics: PhysicsConfig = dataclasses.field(default_factory=PhysicsConfig)
    scene: SceneConfig = dataclasses.field(default_factory=SceneConfig)
    fitness: FitnessConfig = dataclasses.field(default_factory=FitnessConfig)
    variation: VariationConfig = dataclasses.field(default_factory=VariationConfig)
    verify: VerifyConfig = dataclasses.field(default_factory=VerifyConfig)
    discovery: DiscoveryConfig = dataclasses.field(default_factory=DiscoveryConfig)
    ga: GAConfig = dataclasses.field(default_factory=GAConfig)


# Integers must fit the int32 the device state holds them in.
INT_LIMIT = 2**31 - 1
# Config files are small: refuse anything larger (a device or a wrong file, read unbounded).
CONFIG_MAX_BYTES = 1 << 20


def _coerce(value, hint, where: str):
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if hint in (int, float, str, bool) and not isinstance(value, hint) or (
            hint in (int, float) and isinstance(value, bool)):
        raise ConfigError(f"{where} must be {hint.__name__}, got {value!r}")
    if hint is float and not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    if hint is int and abs(value) > INT_LIMIT:
        raise ConfigError(f"{where} = {value} is out of range (at most {INT_LIMIT})")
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
    shown = str(path) if len(str(path)) <= 120 else str(path)[:80] + "..." + str(path)[-30:]
    try:
        if not path.exists():
            raise ConfigError(f"config file not found: {shown}")
        if not path.is_file():
            raise ConfigError(f"config {shown} is not a regular file")
        with open(path, "rb") as f:
            raw = f.read(CONFIG_MAX_BYTES + 1)
    except OSError as err:  # a name too long, a loop of links, no access
        raise ConfigError(f"cannot read config {shown}: {err.strerror or err}") from None
    if len(raw) > CONFIG_MAX_BYTES:
        raise ConfigError(f"config {shown} is larger than {CONFIG_MAX_BYTES // 1024} KiB")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"config {shown} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"malformed TOML in {shown}: {err}") from None
    return merge(base or Config(), data)


def load_tomls(paths, base: Config | None = None) -> Config:
    """``paths`` (``--config A.toml B.toml``) read over ``base`` one after another, each file's
    keys over the ones before; an empty path is a ``ConfigError``."""
    config = base or Config()
    for path in paths or ():
        if not path:
            raise ConfigError("--config: an empty path names no file")
        config = load_toml(path, config)
    return config


def to_dict(config) -> dict:
    """Plain nested dict (for writing the resolved config next to results)."""
    return dataclasses.asdict(config)


def changed(base: dict, other: dict, prefix: str = "") -> dict:
    """The settings of ``other`` (a ``to_dict``) that differ from ``base``'s, by dotted name
    (``{"fitness.final_hold_s": 20.0}``); a setting ``base`` lacks counts as changed."""
    out = {}
    for k, v in other.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            out.update(changed(base[k], v, name + "."))
        elif k not in base or base[k] != v:
            out[name] = v
    return out


# Named presets: TOML files shipped in the package (nao_mjx/configs/, also the repository's
# top-level configs/), applied over the defaults.
PRESETS = ("paper", "cpu", "gpu")


def load_preset(name: str, base: Config | None = None) -> Config:
    """``configs/<name>.toml`` (package data) over ``base`` (defaults when None)."""
    from importlib import resources

    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of: {', '.join(PRESETS)}")
    with resources.as_file(resources.files("nao_mjx").joinpath("configs", f"{name}.toml")) as path:
        return load_toml(path, base)


def default_preset(backend: str) -> str:
    """The preset a run without ``--preset`` uses on a JAX backend (cpu, gpu, tpu...)."""
    return "cpu" if backend == "cpu" else "gpu"

