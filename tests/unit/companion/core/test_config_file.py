"""The shared config plumbing: flags and ``--set`` onto fields, one load, TOML written back."""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import pytest
from pydantic import Field

from companion.core.cli_args import config_error_names_flags, flag_overrides
from companion.core.config_file import FrozenModel, config_to_toml, load_config, set_overrides
from companion.core.errors import ConfigError


class _Section(FrozenModel):
    rate_hz: float = Field(1.0, gt=0)
    name: str = "x"


class _Root(FrozenModel):
    section: _Section = _Section()
    top: int = 0
    path: Path | None = None


def test_flags_map_onto_fields_and_name_themselves() -> None:
    args = argparse.Namespace(rate=2.5, name=None, top=3)
    overrides, given = flag_overrides(args, {"rate": ("section", "rate_hz"), "name": ("section", "name"),
                                             "top": (None, "top")})
    assert overrides == {"section": {"rate_hz": 2.5}, "top": 3}
    assert given == {("section", "rate_hz"): "--rate", (None, "top"): "--top"}
    assert config_error_names_flags("root.top: bad; root.section.rate_hz: bad", "root", given) == \
        "--top (root.top): bad; --rate (root.section.rate_hz): bad"


def test_set_overrides_parse_json_values_and_refuse_malformed_ones() -> None:
    assert set_overrides(["section.rate_hz=2", "section.name=abc", "top=4"], "root") == \
        {"section": {"rate_hz": 2, "name": "abc"}, "top": 4}
    with pytest.raises(ConfigError, match="root: --set expects key=value"):
        set_overrides(["top"], "root")
    with pytest.raises(ConfigError, match="'top' is not a section"):
        set_overrides(["top=1", "top.x=2"], "root")


def test_load_merges_base_file_and_overrides_and_refuses_non_finite(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text("top = 5\n[section]\nname = 'file'\n")
    cfg = load_config(_Root, "root", f, {"section": {"rate_hz": 3.0}}, base={"top": 1, "path": "p"})
    assert (cfg.top, cfg.path, cfg.section.name, cfg.section.rate_hz) == (5, Path("p"), "file", 3.0)
    with pytest.raises(ConfigError, match=r"root\.section\.rate_hz: .*finite"):
        load_config(_Root, "root", None, {"section": {"rate_hz": float("inf")}})


def test_config_to_toml_round_trips() -> None:
    cfg = _Root(section=_Section(rate_hz=0.5, name="n"), top=2)
    text = config_to_toml(cfg)
    assert "path" not in text  # None fields are left out
    assert _Root.model_validate(tomllib.loads(text)) == cfg


def test_host_port_is_one_parser_with_the_callers_lowest_port() -> None:
    from companion.core.cli_args import host_port

    assert host_port("127.0.0.1:14600") == ("127.0.0.1", 14600)
    assert host_port("h:0") is None and host_port("h:0", 0) == ("h", 0)
    assert host_port(":14600") is None and host_port("h:65536") is None and host_port("h:x") is None
