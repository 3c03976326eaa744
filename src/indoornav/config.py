"""Configuration: validated against ``workflow/schemas/config.schema.yaml``, defaults filled in.

Unknown keys are errors that name the key and its nearest valid spelling; type and range
errors name the key path and what was expected. The Snakefile calls :func:`validate_config`
at start, and the package's entry points call :func:`load_config`.
"""

from __future__ import annotations

import copy
import difflib
from pathlib import Path
from typing import Any

import yaml

SCHEMA_PATH = Path(__file__).resolve().parents[2] / "workflow" / "schemas" / "config.schema.yaml"


class ConfigError(ValueError):
    """A config that cannot be used; the message names the key and the fix."""


def load_schema(path: str | Path | None = None) -> dict:
    p = Path(path) if path else SCHEMA_PATH
    if not p.is_file():
        raise ConfigError(f"{p}: config schema missing")
    return yaml.safe_load(p.read_text())


def _resolve(schema: dict, root: dict) -> dict:
    ref = schema.get("$ref")
    if ref:
        if not ref.startswith("#/"):
            raise ConfigError(f"unsupported $ref {ref!r} in schema")
        node = root
        for part in ref[2:].split("/"):
            node = node[part]
        merged = dict(node)
        merged.update({k: v for k, v in schema.items() if k != "$ref"})
        return _resolve(merged, root)
    return schema


def _check_unknown(cfg: Any, schema: dict, root: dict, path: str, where: str) -> None:
    schema = _resolve(schema, root)
    if not isinstance(cfg, dict) or schema.get("type") != "object":
        if isinstance(cfg, list) and isinstance(schema.get("items"), dict):
            for i, item in enumerate(cfg):
                _check_unknown(item, schema["items"], root, f"{path}[{i}]", where)
        return
    props = schema.get("properties", {})
    addl = schema.get("additionalProperties", True)
    for key, value in cfg.items():
        kp = f"{path}.{key}" if path else str(key)
        if key in props:
            _check_unknown(value, props[key], root, kp, where)
        elif isinstance(addl, dict):
            _check_unknown(value, addl, root, kp, where)
        elif addl is False:
            near = difflib.get_close_matches(str(key), list(props), n=1, cutoff=0.5)
            hint = f"; did you mean '{(path + '.') if path else ''}{near[0]}'?" if near else ""
            valid = ", ".join(sorted(props))
            raise ConfigError(f"{where}: unknown config key '{kp}'{hint} (valid keys here: {valid})")


def _fill_defaults(cfg: Any, schema: dict, root: dict) -> Any:
    schema = _resolve(schema, root)
    if schema.get("type") == "object" and isinstance(cfg, dict):
        for key, sub in schema.get("properties", {}).items():
            sub_r = _resolve(sub, root)
            if key not in cfg and "default" in sub_r:
                cfg[key] = copy.deepcopy(sub_r["default"])
            if key in cfg:
                cfg[key] = _fill_defaults(cfg[key], sub_r, root)
        addl = schema.get("additionalProperties")
        if isinstance(addl, dict):
            for key in list(cfg):
                if key not in schema.get("properties", {}):
                    cfg[key] = _fill_defaults(cfg[key], addl, root)
    elif schema.get("type") == "array" and isinstance(cfg, list) and isinstance(schema.get("items"), dict):
        cfg = [_fill_defaults(v, schema["items"], root) for v in cfg]
    return cfg


def validate_config(config: dict, schema_path: str | Path | None = None, where: str = "config") -> dict:
    """Validate ``config`` in place (defaults filled in) and return it."""
    import jsonschema

    schema = load_schema(schema_path)
    if config is None:
        config = {}
    if not isinstance(config, dict):
        raise ConfigError(f"{where}: the config must be a mapping of keys, not {type(config).__name__}")
    _check_unknown(config, schema, schema, "", where)
    filled = _fill_defaults(config, schema, schema)
    config.update(filled)
    validator = jsonschema.Draft7Validator(schema)
    errors = sorted(validator.iter_errors(config), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        key = ".".join(str(p) for p in e.absolute_path) or "(top level)"
        raise ConfigError(f"{where}: config key '{key}': {e.message}")
    _check_semantics(config, where)
    return config


def _check_semantics(cfg: dict, where: str) -> None:
    """Cross-key checks that a JSON schema cannot express."""
    areas = cfg.get("areas", [])
    if len(set(areas)) != len(areas):
        raise ConfigError(f"{where}: config key 'areas' lists an area twice: {areas}")
    learn = cfg.get("learning", {})
    for key in ("train_areas", "test_areas"):
        for a in learn.get(key, []) or []:
            if a not in areas:
                raise ConfigError(f"{where}: config key 'learning.{key}' names {a!r}, which is not in 'areas' {areas}")
    if set(learn.get("train_areas", []) or []) & set(learn.get("test_areas", []) or []):
        raise ConfigError(f"{where}: 'learning.train_areas' and 'learning.test_areas' overlap; test areas must be unseen")
    for name in (cfg.get("scenes", {}).get("per_area") or {}):
        if name not in areas:
            raise ConfigError(f"{where}: config key 'scenes.per_area.{name}' names an area not in 'areas' {areas}")
    robot = cfg.get("robot", {})
    if robot and robot.get("camera_height", 0) > robot.get("height", 1e9):
        raise ConfigError(
            f"{where}: robot.camera_height ({robot['camera_height']}) is above robot.height ({robot['height']})"
        )


def load_config(path: str | Path, overrides: dict | None = None) -> dict:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: config file missing")
    try:
        cfg = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: not valid YAML: {e}") from None
    if overrides:
        cfg.update(overrides)
    return validate_config(cfg, where=str(p))
