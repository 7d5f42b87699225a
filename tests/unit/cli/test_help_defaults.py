"""Every command's --help says what each option is when it is not given: argparse shows the
default of an option that has one, and an option whose default is "none" says in its help what
happens without it."""

from __future__ import annotations

import argparse
from collections.abc import Callable

import pytest

from companion.commands import companion
from policies.commands import (
    uav_bench,
    uav_episode,
    uav_eval,
    uav_missions,
    uav_plot,
    uav_pretrain,
    uav_ship,
    uav_train,
)
from simulator.commands import uav_fly, uav_sim, uav_sim_bench, uav_soak

COMMANDS: dict[str, Callable] = {
    "companion": companion.main, "uav-sim": uav_sim.main, "uav-fly": uav_fly.main, "uav-soak": uav_soak.main,
    "uav-sim-bench": uav_sim_bench.main, "uav-eval": uav_eval.main, "uav-episode": uav_episode.main,
    "uav-train": uav_train.main, "uav-pretrain": uav_pretrain.main, "uav-ship": uav_ship.main,
    "uav-bench": uav_bench.main, "uav-plot": uav_plot.main, "uav-missions": uav_missions.main,
}
_FLAGS = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._CountAction,
          argparse._AppendConstAction, argparse._StoreConstAction, argparse._HelpAction,
          argparse._VersionAction)


def _parsers(entry: Callable, monkeypatch: pytest.MonkeyPatch) -> list[argparse.ArgumentParser]:
    """The command's parser and every subcommand's, as argparse builds them for --help."""
    seen: list[argparse.ArgumentParser] = []

    def grab(self: argparse.ArgumentParser, file: object = None) -> None:
        seen.append(self)
        raise SystemExit(0)

    monkeypatch.setattr(argparse.ArgumentParser, "print_help", grab)
    with pytest.raises(SystemExit):
        entry(["--help"])
    out = list(seen)
    for parser in seen:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                out.extend(action.choices.values())
    return out


def _silent(parser: argparse.ArgumentParser) -> list[str]:
    gaps = []
    for a in parser._actions:
        if not a.option_strings or isinstance(a, _FLAGS) or a.help == argparse.SUPPRESS or a.required:
            continue
        # argparse prints no "(default: X)" for an option without help; None has no default to show
        if not (a.help or "").strip() or (a.default is None and "default" not in a.help):
            gaps.append(a.option_strings[-1])
    return gaps


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_option_says_what_it_is_when_not_given(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    parsers = _parsers(COMMANDS[name], monkeypatch)
    assert parsers
    gaps = {p.prog: _silent(p) for p in parsers}
    assert not any(gaps.values()), gaps
