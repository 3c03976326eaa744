"""Configuration: one validation against the schema, defaults filled in, cross-key checks.

The schema ships inside the package (``indoornav/schemas/config.schema.yaml``; in the checkout
it is ``workflow/schemas/config.schema.yaml``). Unknown keys are errors that name the key and
its nearest valid spelling; type and range errors name the key path and what was expected;
cross-key checks (ranges whose minimum exceeds their maximum, areas named by the learning keys,
variants named by ``default_*``, empty sections, sizes that cannot work together) run in the
same pass, so a config fails at start, naming the key. The Snakefile (``common.smk``) and
every CLI command call :func:`validate_config` (the CLI through :func:`load_config_files`).
"""

from __future__ import annotations

import copy
import difflib
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Iterable

import yaml

log = logging.getLogger(__name__)

_PKG_SCHEMA = Path(__file__).resolve().parent / "schemas" / "config.schema.yaml"
_REPO_SCHEMA = Path(__file__).resolve().parents[2] / "workflow" / "schemas" / "config.schema.yaml"
SCHEMA_PATH = _PKG_SCHEMA if _PKG_SCHEMA.is_file() else _REPO_SCHEMA

# Sections whose keys are variant names: an empty mapping in a user's config would be merged
# with (not replace) the variants of config/config.yaml.
VARIANT_SECTIONS = {"datasets": "default_datasets", "models": "default_models"}

# [min, max] pairs of the synthetic generator.
_RANGE_KEYS = ("width_range", "depth_range", "ceiling_height", "door_width", "hallway_width")


class ConfigError(ValueError):
    """A config that cannot be used; the message names the key and the fix."""


def load_schema(path: str | Path | None = None) -> dict:
    p = Path(path) if path else SCHEMA_PATH
    if not p.is_file():
        raise ConfigError(f"{p}: config schema missing (reinstall indoornav)")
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


def validate_config(config: dict, schema_path: str | Path | None = None, where: str = "config",
                    user_files: Iterable[str | Path] = ()) -> dict:
    """Validate ``config`` in place (defaults filled in, cross-key checks) and return it.

    ``user_files`` are the config files merged on top of the defaults (Snakemake's
    ``--configfile``): they are read again to catch what the merge hides (``datasets: {}``).
    """
    import jsonschema

    for f in user_files or ():
        check_user_file(f)
    schema = load_schema(schema_path)
    if config is None:
        config = {}
    if not isinstance(config, dict):
        raise ConfigError(f"{where}: the config must be a mapping of keys, not {type(config).__name__}")
    _check_unknown(config, schema, schema, "", where)
    filled = _fill_defaults(config, schema, schema)
    config.update(filled)
    validator = jsonschema.Draft7Validator(schema)
    errors = sorted(validator.iter_errors(config), key=lambda e: [str(p) for p in e.absolute_path])
    if errors:
        e = errors[0]
        key = ".".join(str(p) for p in e.absolute_path) or "(top level)"
        msg = e.message
        if e.validator == "type":
            want = e.validator_value if isinstance(e.validator_value, list) else [e.validator_value]
            words = " or ".join(_TYPE_WORDS.get(w, w) for w in want)
            msg = f"{e.instance!r} is {_TYPE_WORDS.get(_json_type(e.instance), type(e.instance).__name__)}; expected {words}"
        raise ConfigError(f"{where}: config key '{key}': {msg} (see config/README.md)")
    _add_training_floors(config, where)
    _room_policies_default(config)
    _check_semantics(config, where)
    canonical = _sorted_keys(config)
    config.clear()  # in place: the Snakefile's ``config`` object stays the same object
    config.update(canonical)
    return config


def _add_training_floors(cfg: dict, where: str) -> None:
    """``learning.extra_synthetic_floors: N`` adds N seeded synthetic floors to ``areas`` and to
    ``learning.train_areas`` (the next free ``Area_<k>`` names; synthetic whatever the scenes
    source): data at the scale learning needs without listing every floor."""
    learn = cfg.get("learning") or {}
    n = int(learn.get("extra_synthetic_floors") or 0)
    if n <= 0:
        return
    areas = list(cfg.get("areas") or [])
    nums = [int(a.split("_", 1)[1]) for a in areas if a.startswith("Area_") and a.split("_", 1)[1].isdigit()]
    test = set(learn.get("test_areas") or [])
    start = max(nums, default=0) + 1
    extra = [f"Area_{k}" for k in range(start, start + n)]
    clash = sorted(set(extra) & test)
    if clash:
        raise ConfigError(f"{where}: config key 'learning.extra_synthetic_floors' would add {clash}, named in "
                          "learning.test_areas; name the test areas among 'areas'")
    cfg["areas"] = areas + extra
    learn["train_areas"] = list(learn.get("train_areas") or []) + extra
    scenes = cfg.setdefault("scenes", {})
    if scenes.get("source", "synthetic") != "synthetic":
        per = scenes.setdefault("per_area", {})
        for a in extra:
            per.setdefault(a, {"source": "synthetic", "root": "resources/synthetic"})


def _sorted_keys(obj: Any) -> Any:
    """Mappings with their keys sorted, at every depth. Snakemake compares a job's params by
    ``repr``, so without this a config file whose keys were only reordered would rerun jobs."""
    if isinstance(obj, dict):
        return {k: _sorted_keys(obj[k]) for k in sorted(obj, key=str)}
    if isinstance(obj, list):
        return [_sorted_keys(v) for v in obj]
    return obj


_TYPE_WORDS = {"object": "a mapping of keys (key: value)", "array": "a list", "string": "a string",
               "number": "a number", "integer": "a whole number", "boolean": "true or false", "null": "null"}


def _json_type(v: Any) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "number"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "array"
    if isinstance(v, dict):
        return "object"
    return "null" if v is None else type(v).__name__


def _near(name: str, names: Iterable[str]) -> str:
    near = difflib.get_close_matches(str(name), list(names), n=1, cutoff=0.5)
    return f" (did you mean {near[0]!r}?)" if near else ""


def _room_policies_default(cfg: dict) -> None:
    """``evaluation.rooms.policies: null``: the expert, the classical agent under the room-graph
    planner, each default model sent to the room's point, each behaviour-conditioned model under
    the planner."""
    rooms = (cfg.get("evaluation") or {}).get("rooms")
    if rooms is None or rooms.get("policies") is not None:
        return
    models = cfg.get("models") or {}
    pols = ["expert", "mapping_agent+rooms"] + [m for m in cfg.get("default_models") or [] if m in models]
    pols += [f"{m}+rooms" for m, mc in sorted(models.items()) if (mc or {}).get("condition") == "behavior"]
    rooms["policies"] = pols


def learning_in_default_target(cfg: dict) -> bool:
    """Whether the default target trains and evaluates (some default dataset and model)."""
    return bool(cfg.get("default_datasets")) and bool(cfg.get("default_models"))


def _check_semantics(cfg: dict, where: str) -> None:
    """Cross-key checks that a JSON schema cannot express, each naming the key and the fix."""
    areas = list(cfg.get("areas", []))
    if len(set(areas)) != len(areas):
        raise ConfigError(f"{where}: config key 'areas' lists an area twice: {areas}")
    for name in (cfg.get("scenes", {}).get("per_area") or {}):
        if name not in areas:
            raise ConfigError(f"{where}: config key 'scenes.per_area.{name}' names an area not in 'areas' {areas}"
                              f"{_near(name, areas)}; add it to 'areas' or remove the override")

    syn = cfg.get("scenes", {}).get("synthetic") or {}
    for key in _RANGE_KEYS:
        r = syn.get(key)
        if isinstance(r, list) and len(r) == 2 and r[0] > r[1]:
            raise ConfigError(f"{where}: config key 'scenes.synthetic.{key}' = {r}: the minimum is above the "
                              f"maximum; write it [min, max], e.g. [{r[1]}, {r[0]}]")

    robot = cfg.get("robot", {})
    if robot and robot.get("camera_height", 0) > robot.get("height", 1e9):
        raise ConfigError(
            f"{where}: robot.camera_height ({robot['camera_height']}) is above robot.height ({robot['height']}); "
            "the camera must sit within the robot's height: lower robot.camera_height or raise robot.height"
        )
    res = (cfg.get("floorplan") or {}).get("resolution")
    radius = robot.get("radius") if robot else None
    if res is not None and radius is not None and res > radius:
        raise ConfigError(
            f"{where}: config key 'floorplan.resolution' = {res} m per pixel is coarser than robot.radius = "
            f"{radius} m: such a floor plan cannot show the doorways and corridors the robot fits through; "
            "use a resolution of at most the robot radius (0.05 is the default)"
        )

    models = cfg.get("models") or {}
    if "rooms" in models:
        raise ConfigError(f"{where}: config key 'models.rooms': 'rooms' names the room-goal evaluation's folder "
                          "(results/eval/<dataset>/rooms); give the model another name")
    for name in cfg.get("default_models") or []:
        if (models.get(name) or {}).get("condition") == "behavior":
            raise ConfigError(f"{where}: config key 'default_models' lists {name!r}, a behaviour-conditioned model "
                              "(models.{name}.condition: behavior): it needs behaviour commands, which only the room-goal "
                              "evaluation gives; list it in evaluation.rooms.policies as '{name}+rooms' instead".replace("{name}", name))
    rooms = (cfg.get("evaluation") or {}).get("rooms") or {}
    if rooms.get("enabled", True) and learning_in_default_target(cfg):
        for p in rooms.get("policies") or []:
            base = p.removesuffix("+rooms")
            if base not in ("expert", "mapping_agent") and base not in models:
                raise ConfigError(f"{where}: config key 'evaluation.rooms.policies' lists {p!r}: not expert, "
                                  f"mapping_agent or a model of 'models' ({', '.join(sorted(models))}){_near(base, models)}; "
                                  "add the model or remove it from the list")
            if (models.get(base) or {}).get("condition") == "behavior" and not p.endswith("+rooms"):
                raise ConfigError(f"{where}: config key 'evaluation.rooms.policies' lists {p!r}, a behaviour-conditioned "
                                  f"model without the room-graph planner; write '{base}+rooms'")
    traj = cfg.get("trajectories") or {}
    if traj:
        n, shards = traj.get("paths_per_area", 1), traj.get("n_shards", 1)
        per = -(-n // shards) if n else 0  # the split of trajectories.shard_path_ids
        empty = [k for k in range(shards) if k * per >= n]
        if empty:
            raise ConfigError(
                f"{where}: config key 'trajectories.paths_per_area' = {n} leaves shard_{empty[0]:03d} of "
                f"trajectories.n_shards = {shards} without a path ({per} per shard): every shard "
                f"needs one (the renders and their strips read each shard); set paths_per_area to a multiple of "
                f"n_shards (at least {shards}) or lower n_shards"
            )
        lo, hi = traj.get("min_geodesic_m"), traj.get("max_geodesic_m")
        if lo is not None and hi is not None and lo >= hi:
            raise ConfigError(f"{where}: config key 'trajectories.min_geodesic_m' = {lo} is not below "
                              f"trajectories.max_geodesic_m = {hi}; no start/goal pair can be drawn")
        ev = cfg.get("evaluation") or {}
        elo = ev.get("min_geodesic_m") if ev.get("min_geodesic_m") is not None else lo
        ehi = ev.get("max_geodesic_m") if ev.get("max_geodesic_m") is not None else hi
        if elo is not None and ehi is not None and elo >= ehi:
            raise ConfigError(f"{where}: config keys 'evaluation.min_geodesic_m' = {elo} and "
                              f"'evaluation.max_geodesic_m' = {ehi} (null means the trajectories value): the minimum "
                              "is not below the maximum; no evaluation episode can be drawn")

    for section, default_key in VARIANT_SECTIONS.items():
        defined = cfg.get(section)
        if not isinstance(defined, dict):
            continue
        for name in cfg.get(default_key) or []:
            if name not in defined:
                if not defined:
                    raise ConfigError(
                        f"{where}: config key '{section}' is empty but '{default_key}' lists {name!r}: define the "
                        f"variant under '{section}', or set '{default_key}: []' for a run without them"
                    )
                raise ConfigError(
                    f"{where}: config key '{default_key}' names {name!r}{_near(name, defined)}, which is not defined "
                    f"under '{section}' (defined: {', '.join(defined)}); define it or remove it from {default_key}"
                )
        if len(set(cfg.get(default_key) or [])) != len(cfg.get(default_key) or []):
            raise ConfigError(f"{where}: config key '{default_key}' lists a variant twice: {cfg[default_key]}")

    learn = cfg.get("learning") or {}
    if learn:
        train, test = list(learn.get("train_areas") or []), list(learn.get("test_areas") or [])
        named = train + test
        missing = [a for a in named if a not in areas]
        if learning_in_default_target(cfg):
            if missing and len(missing) == len(named) and named:
                # A run over other areas (a floor-plan-only config): run what it can, say what is left out.
                log.warning(
                    "%s: learning.train_areas %s and learning.test_areas %s name no area of 'areas' %s: the default "
                    "target builds scenes, floor plans, trajectories and renders only (set the learning areas to "
                    "areas of this run to train and evaluate)", where, train, test, areas)
                cfg["default_models"] = []
            else:
                for key, lst in (("train_areas", train), ("test_areas", test)):
                    if not lst:
                        raise ConfigError(
                            f"{where}: config key 'learning.{key}' is empty: training needs areas to train on and an "
                            "unseen area to test on; name areas of 'areas', or set 'default_models: []' for a run "
                            "without training")
                    for a in lst:
                        if a not in areas:
                            raise ConfigError(
                                f"{where}: config key 'learning.{key}' names {a!r}{_near(a, areas)}, which is not in "
                                f"'areas' {areas}; add it to 'areas' or remove it from learning.{key}")
        if set(train) & set(test):
            raise ConfigError(f"{where}: 'learning.train_areas' and 'learning.test_areas' overlap in "
                              f"{sorted(set(train) & set(test))}; test areas must be unseen in training")


# ----------------------------------------------------------------------------------------
# Config files (the CLI; Snakemake reads them itself)
# ----------------------------------------------------------------------------------------


def read_config_file(path: str | Path, what: str = "config file") -> dict:
    """A YAML mapping from ``path``; missing files, bad YAML and non-mappings name the file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: {what} missing" + (" (it is a folder)" if p.is_dir() else ""))
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}{line}: not valid YAML ({getattr(e, 'problem', None) or e}); fix the syntax") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{p}: cannot read the {what} ({e})") from None
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ConfigError(f"{p}: expected a mapping of config keys (key: value lines), not a {type(doc).__name__}")
    return doc


def check_user_file(path: str | Path) -> None:
    """Catch what Snakemake's merge of ``path`` over the defaults would hide."""
    doc = read_config_file(path)
    for section, default_key in VARIANT_SECTIONS.items():
        if section in doc and isinstance(doc[section], dict) and not doc[section]:
            raise ConfigError(
                f"{path}: config key '{section}' is empty ({section}: {{}}); a config file is merged key by key on "
                f"top of config/config.yaml, so an empty '{section}' keeps its variants and the default ones would "
                f"be built; to build none set '{default_key}: []', or define the variants you want"
            )


def merge_config(base: dict, over: Mapping) -> dict:
    """Snakemake's merge of a ``--configfile`` over the defaults: mappings key by key, the rest replaced."""
    for key, value in over.items():
        if isinstance(value, Mapping):
            sub = base.get(key)
            base[key] = merge_config(sub if isinstance(sub, dict) else {}, value)
        else:
            base[key] = copy.deepcopy(value)
    return base


def load_config_files(files: Iterable[str | Path], defaults: str | Path | None = None) -> dict:
    """``defaults`` (when given and present) with ``files`` merged on top, as the workflow does; validated."""
    files = [Path(f) for f in files]
    cfg: dict = {}
    if defaults is not None and Path(defaults).is_file():
        cfg = read_config_file(defaults)
    for f in files:
        check_user_file(f)
        cfg = merge_config(cfg, read_config_file(f))
    where = str(files[-1]) if files else str(defaults or "config")
    return validate_config(cfg, where=where)
