"""Loading configs: YAML presets with ``extends``, ``--set key=value`` overrides, one-line errors."""

from __future__ import annotations

import reprlib
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from rmtl.config.schema import Config
from rmtl.errors import ConfigError

# Presets ship inside the package (package data), so a non-editable install finds them too.
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def resolve_preset(name_or_path: str | Path) -> Path:
    """A config path, or a preset name shipped in ``rmtl/configs/`` (``smoke``, ``paper/stage1_rmtl``)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    for cand in (CONFIG_DIR / p, CONFIG_DIR / f"{p}.yaml"):
        if cand.is_file() and not _is_sweep_file(cand):
            return cand
    if p.is_file():
        return p
    if p.is_dir():
        raise ConfigError(f"config '{name_or_path}' is a folder, not a YAML file or preset name")
    presets = sorted(
        str(q.relative_to(CONFIG_DIR).with_suffix(""))
        for q in CONFIG_DIR.rglob("*.yaml")
        if not _is_sweep_file(q)
    )
    raise ConfigError(f"config '{name_or_path}' not found; presets: {', '.join(presets)}")


def _is_sweep_file(path: Path) -> bool:
    """Sweep files (``rmtl sweep``) ship beside the presets, in ``configs/sweeps/``."""
    return path.resolve().parent == (CONFIG_DIR / "sweeps").resolve()


def read_yaml_with_extends(path: Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a YAML config, merging it over the file named by its ``extends`` key (if any)."""
    path = path.resolve()
    if path in _seen:
        raise ConfigError(f"{path}: 'extends' loops back to itself")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: not UTF-8 text (byte {exc.object[exc.start : exc.start + 1]!r} at "
            f"{exc.start}); save the preset as UTF-8"
        ) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping")
    parent = data.pop("extends", None)
    if parent:
        base = read_yaml_with_extends(_extends_target(path, parent), (*_seen, path))
        data = _deep_merge(base, data)
    return data


def _extends_target(path: Path, parent) -> Path:
    """``extends:`` names a file (relative to the extending one) or a shipped preset."""
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: 'extends' must be a file path or preset name, got {parent!r}")
    rel = path.parent / parent
    if rel.is_file():
        return rel
    for cand in (CONFIG_DIR / parent, CONFIG_DIR / f"{parent}.yaml"):
        if cand.is_file() and not _is_sweep_file(cand):
            return cand
    raise ConfigError(
        f"{path}: 'extends: {parent}' is neither a file (looked for {rel}) nor a shipped preset "
        "(e.g. extends: oracle or extends: pick_place/oracle)"
    )


def parse_override(text: str) -> tuple[list[str], Any]:
    """``ppo.learning_rate=1e-4`` -> (["ppo", "learning_rate"], 1e-4). Values are YAML."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. ppo.learning_rate=1e-4")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set {text!r}: empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw
    return key.split("."), value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    data = dict(data)
    for text in overrides:
        path, value = parse_override(text)
        node = data
        for part in path[:-1]:
            nxt = node.get(part)
            if nxt is None:
                nxt = {}
            elif not isinstance(nxt, dict):
                raise ConfigError(f"--set {text!r}: '{part}' is not a section")
            node[part] = dict(nxt)
            node = node[part]
        node[path[-1]] = value
    return data


def _union_member(ann, tag: str) -> type[BaseModel] | None:
    """The member of a tagged union (``selector``: rule | manager) whose ``kind`` is ``tag``."""
    import typing

    for arg in typing.get_args(ann):
        for member in typing.get_args(arg) or (arg,):
            if isinstance(member, type) and issubclass(member, BaseModel):
                kind = member.model_fields.get("kind")
                if kind is not None and tag in typing.get_args(kind.annotation):
                    return member
    return None


def _walk(loc: tuple) -> tuple[list[str], type[BaseModel] | None, str | None]:
    """The dotted key of a validation error's location (without a tagged union's tag), the
    model holding its last part, and the union tag passed on the way (if any)."""
    model: type[BaseModel] | None = Config
    key: list[str] = []
    tag = None
    i = 0
    while i < len(loc):
        part = str(loc[i])
        key.append(part)
        if i == len(loc) - 1:
            break
        field = model.model_fields.get(part) if model else None
        ann = getattr(field, "annotation", None) if field else None
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            model = ann
        elif ann is not None and i + 1 < len(loc) and _union_member(ann, str(loc[i + 1])):
            tag = str(loc[i + 1])
            model = _union_member(ann, tag)
            i += 1  # the tag is not a key the user wrote
        else:
            model = None
        i += 1
    return key, model, tag


def _allowed_keys(loc: tuple) -> list[str]:
    _, model, _ = _walk(loc)
    return sorted(model.model_fields) if model is not None else []


def format_validation_error(exc: ValidationError) -> str:
    """The first problem, as one line naming the dotted key."""
    err = exc.errors()[0]
    loc = tuple(err.get("loc", ()))
    parts, _, tag = _walk(loc) if loc else ([], None, None)
    key = ".".join(parts) or "<config>"
    if err["type"] == "extra_forbidden":
        allowed = _allowed_keys(loc)
        hint = f"; allowed with {parts[0]}.kind={tag}: " if tag else "; allowed: "
        hint = f"{hint}{', '.join(allowed)}" if allowed else ""
        return f"unknown config key '{key}'{hint}"
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
        head = msg.split(" ", 1)[0]
        if not loc or (head.endswith(":") and ("." in head or "[" in head)):
            return msg  # a cross-field check that names its own key
    return f"config key '{key}': {msg} (got {_short(err.get('input'))})"


def _short(value, limit: int = 120) -> str:
    """A value's repr for an error line, cut to ``limit`` characters (a YAML alias bomb expands
    to megabytes: the line must stay a line)."""
    r = reprlib.Repr()
    r.maxstring, r.maxother, r.maxlist, r.maxdict, r.maxlevel = limit, limit, 8, 8, 3
    text = r.repr(value)
    return text if len(text) <= limit + 20 else text[:limit] + "...(cut)"


def config_from_dict(data: dict) -> Config:
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc)) from None


def load_run_config(run_dir: Path, overrides: list[str] | None = None) -> Config:
    """A run directory's ``config.yaml`` as a :class:`Config` (``overrides``: ``--set`` texts on
    top, e.g. a resumed run's new ``run.total_steps``).

    Raises:
        ConfigError: as for any config; where the run's task is not known here and the run
            recorded the module that registered it (``meta.json``'s ``task_module``), the one
            line names that module and how to provide it. rmtl never imports it on the run's
            word: a run directory cannot make rmtl run code (docs/security.md).
    """
    import json
    import shlex

    from rmtl.tasks import TASKS_ENV, TaskModuleError, UnknownTaskError, get_task

    run_dir = Path(run_dir)
    data = read_yaml_with_extends(run_dir / "config.yaml")
    name = data.get("task")
    try:
        ref = json.loads((run_dir / "meta.json").read_text()).get("task_module")
    except (OSError, ValueError, AttributeError):
        ref = None
    if isinstance(ref, str) and ref and isinstance(name, str):
        try:
            get_task(name)
        except TaskModuleError as exc:  # RMTL_TASKS names a module that fails: that, first
            raise ConfigError(str(exc)) from None
        except UnknownTaskError:
            raise ConfigError(
                f"{run_dir}: its task {name!r} is not known here; the run was made with it from "
                f"{ref} (its meta.json): set {TASKS_ENV}={shlex.quote(ref)} before the command "
                "(rmtl does not import a module because a run directory names it)"
            ) from None
    data = apply_overrides(data, overrides or [])
    return config_from_dict(data)


def load_config(name_or_path: str | Path, overrides: list[str] | None = None) -> Config:
    """Load a preset or YAML file, apply ``--set`` overrides, validate.

    Raises:
        ConfigError: one line naming the bad key and what is allowed.
    """
    path = resolve_preset(name_or_path)
    data = read_yaml_with_extends(path)
    data.setdefault("preset", str(path.stem) if path.parent == CONFIG_DIR else _preset_name(path))
    data = apply_overrides(data, overrides or [])
    return config_from_dict(data)


def _preset_name(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(CONFIG_DIR).with_suffix(""))
    except ValueError:
        return path.stem


def config_docs(cfg: Config) -> str:
    """Every key of ``cfg`` with its value and its field docstring, one per line."""
    lines: list[str] = []

    def walk(model: BaseModel, prefix: str) -> None:
        for name, field in type(model).model_fields.items():
            value = getattr(model, name)
            key = f"{prefix}{name}"
            if isinstance(value, BaseModel):
                walk(value, f"{key}.")
                continue
            doc = " ".join((field.description or "").split())
            shown = yaml.safe_dump(
                value.model_dump(mode="json") if isinstance(value, BaseModel) else _plain(value),
                default_flow_style=True,
                width=10**6,
            ).strip()
            shown = shown.removesuffix("...").strip()
            lines.append(f"{key} = {shown}" + (f"  # {doc}" if doc else ""))

    walk(cfg, "")
    return "\n".join(lines) + "\n"


def _plain(v):
    if isinstance(v, BaseModel):
        return v.model_dump(mode="json")
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


def dump_config(cfg: Config) -> str:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
