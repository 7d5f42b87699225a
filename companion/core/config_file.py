"""Loading a process's root config: a TOML file merged with CLI overrides, validated once.

Shared by ``companion`` and ``uav-sim`` so both fail the same way, naming the field
(``companion.watchdog.lidar_zero_s: …``, ``sim.timing.bogus: unknown key``). Standard
library and pydantic only; nothing here is on the decision path.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from companion.core.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


def load_config(model: type[M], root: str, path: Path | None = None,
                overrides: dict[str, Any] | None = None) -> M:
    """Validate ``model`` from the TOML at ``path`` (optional) updated by ``overrides``.

    ``overrides`` maps a section to ``{key: value}`` (merged into that table) or a top-level
    key to a value.
    """
    data: dict[str, Any] = {}
    if path is not None:
        from companion.core.cli_args import input_file

        try:
            data = tomllib.loads(input_file(path, "--config").read_text(encoding="utf-8"))
        except UnicodeDecodeError as exc:
            raise ConfigError(f"--config: {path} is not a text (UTF-8 TOML) file: {exc.reason} at byte "
                              f"{exc.start}") from exc
        except OSError as exc:
            raise ConfigError(f"--config: cannot read {path}: {exc.strerror or exc}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--config: {path} is not valid TOML: {exc}") from exc
    from_file = {k: set(v) if isinstance(v, dict) else None for k, v in data.items()}
    for key, value in (overrides or {}).items():
        if isinstance(value, dict):
            section = data.setdefault(key, {})
            if not isinstance(section, dict):
                raise ConfigError(f"{root}.{key}: must be a table")
            section.update(value)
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
