"""A command's root config: the base model every config section derives from, a TOML file
merged with the command-line overrides and validated once, and the resolved config written
back as TOML.

Shared by ``companion``, ``uav-sim``, ``uav-train`` and ``uav-pretrain`` so all fail the same
way, naming the field (``companion.watchdog.lidar_zero_s: …``, ``sim.timing.bogus: unknown
key``, ``train.curriculum.beta_start: …``). Overrides come from flags mapped onto fields
(:func:`companion.core.cli_args.flag_overrides`) or from ``--set key=value``
(:func:`set_overrides`). Standard library, pydantic and tomli-w only; nothing here is on the
decision path.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, TypeVar

import tomli_w
from pydantic import BaseModel, ConfigDict, ValidationError

from companion.core.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


class FrozenModel(BaseModel):
    """The base of every config model: immutable, unknown keys refused, every number finite
    (NaN and ±inf refused: no threshold is switched off by an infinite value)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


def set_overrides(items: list[str], root: str) -> dict[str, Any]:
    """``--set section.key=value`` strings → the nested overrides :func:`load_config` takes;
    a value is parsed as JSON when it can be (numbers, booleans, lists), a string otherwise.
    Malformed ones raise ConfigError."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{root}: --set expects key=value, got {item!r}")
        parts = key.strip().split(".")
        node = out
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"{root}.{key}: {p!r} is not a section")
            node = nxt
        try:
            node[parts[-1]] = json.loads(value)
        except json.JSONDecodeError:
            node[parts[-1]] = value
    return out


def load_config(model: type[M], root: str, path: Path | None = None,
                overrides: dict[str, Any] | None = None, base: dict[str, Any] | None = None) -> M:
    """Validate ``model`` from ``base`` (optional), its top-level keys replaced by the TOML at
    ``path`` (optional), updated by ``overrides``.

    ``overrides`` maps a section to ``{key: value}`` (merged into that table) or a top-level
    key to a value.
    """
    data: dict[str, Any] = dict(base or {})
    if path is not None:
        from companion.core.cli_args import input_file

        try:
            from_toml = tomllib.loads(input_file(path, "--config").read_text(encoding="utf-8"))
        except UnicodeDecodeError as exc:
            raise ConfigError(f"--config: {path} is not a text (UTF-8 TOML) file: {exc.reason} at byte "
                              f"{exc.start}") from exc
        except OSError as exc:
            raise ConfigError(f"--config: cannot read {path}: {exc.strerror or exc}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--config: {path} is not valid TOML: {exc}") from exc
        data.update(from_toml)
    else:
        from_toml = {}
    from_file = {k: set(v) if isinstance(v, dict) else None for k, v in from_toml.items()}
    for key, value in (overrides or {}).items():
        if isinstance(value, dict):
            section = data.get(key, {})
            if not isinstance(section, dict):
                raise ConfigError(f"{root}.{key}: must be a table")
            data[key] = {**section, **value}  # a copy: ``base`` is the caller's
        else:
            data[key] = value
    given = {k: set(v) if isinstance(v, dict) else None for k, v in (overrides or {}).items()}

    def origin(loc: tuple) -> str:
        """`` (in --config FILE)`` for a value (or a whole section) the file set and no flag overrode."""
        if not loc or loc[0] not in from_file:
            return ""
        keys, flags = from_file[loc[0]], given.get(loc[0]) or set()
        if len(loc) == 1:  # a whole section or a top-level value: the file's unless a flag touched it
            return "" if loc[0] in given else f" (in --config {path})"
        return f" (in --config {path})" if keys is None or (loc[1] in keys and loc[1] not in flags) else ""

    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError.from_validation(exc, root, origin if path is not None else None) from exc


def config_to_toml(config: BaseModel) -> str:
    """The resolved ``config`` as TOML (``None`` fields left out): what a run writes beside its
    results, loadable again with :func:`load_config`."""
    def drop_none(d: dict[str, Any]) -> dict[str, Any]:
        return {k: drop_none(v) if isinstance(v, dict) else v for k, v in d.items() if v is not None}

    return tomli_w.dumps(drop_none(config.model_dump(mode="json")))
