"""The command line explains itself: a description for every subcommand, help on every option, defaults shown."""
from __future__ import annotations

import argparse

import pytest

from lana_explain.cli import build_parser


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, action.choices


def test_every_subcommand_has_a_description_and_every_option_help():
    parser, subs = _subparsers()
    assert "LANA" in parser.description and "toy houses" in parser.description
    assert len(subs) >= 12
    for name, p in subs.items():
        assert p.description and len(p.description) > 15, name
        for a in p._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            assert a.help and a.help.strip(), f"{name} {a.option_strings}: no help"


@pytest.mark.parametrize("command, shown", [
    ("explain", ["--max-actions MAX_ACTIONS", "(default: 15)", "(default: val_unseen)", "(default: cumulative)"]),
    ("figures", ["(default: figures)", "(default: 30)"]),
    ("map", ["(default: 120)"]),
    ("diagnose", ["(default: val_unseen)", "(default: 128)", "(default: mt)"]),
])
def test_defaults_are_shown(command, shown, capsys):
    _, subs = _subparsers()
    text = " ".join(subs[command].format_help().split())
    for s in shown:
        assert s in text, (command, s)
    assert "(default: None)" not in text and "(default: False)" not in text
