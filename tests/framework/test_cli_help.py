"""Every ``dcvla`` command's help, walked from the real parser: plain text, and made the same one way."""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator

import pytest

from framework.cli import build_parser, main

# reStructuredText that docstrings carry and a terminal shows raw: inline literals, interpreted text
# (`x`) and roles (:func:`f`, :class:`C`, ...)
RST = re.compile(r"``|`[^`\n]+`|:(?:func|class|meth|data|mod|attr|obj|exc|ref|doc|py:\w+):`")


def _walk(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ("dcvla",)
) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _walk(child, (*path, name))


def _texts(parser: argparse.ArgumentParser) -> Iterator[tuple[str, str]]:
    """Every piece of text the parser's help shows, with where it comes from."""
    yield "description", parser.description or ""
    yield "epilog", parser.epilog or ""
    for action in parser._actions:
        yield f"help of {'/'.join(action.option_strings) or action.dest}", action.help or ""
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                yield f"help of subcommand {choice.dest}", choice.help or ""
    yield "rendered --help", parser.format_help()


COMMANDS = list(_walk(build_parser()))


def test_the_walk_reaches_nested_commands() -> None:
    paths = {" ".join(path) for path, _ in COMMANDS}
    expected = {"dcvla serve", "dcvla data generate tabletop", "dcvla bench serve", "dcvla analyze tir"}
    assert expected <= paths and len(paths) >= 35  # 35 by hand: 13 top-level, 8 under data, 14 below


@pytest.mark.parametrize("path, parser", COMMANDS, ids=[" ".join(p) for p, _ in COMMANDS])
def test_help_has_no_rst_markup(path: tuple[str, ...], parser: argparse.ArgumentParser) -> None:
    for where, text in _texts(parser):
        found = RST.search(text)
        assert found is None, f"{' '.join(path)}: {where} holds RST markup {found.group()!r}: {text!r}"


@pytest.mark.parametrize("path, parser", COMMANDS, ids=[" ".join(p) for p, _ in COMMANDS])
def test_commands_are_made_one_way(path: tuple[str, ...], parser: argparse.ArgumentParser) -> None:
    """Made by framework.core.cli: a description on every --help, groups that require a named COMMAND."""
    assert parser.description, f"{' '.join(path)} --help has no description"
    groups = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    for group in groups:
        assert group.required and group.metavar, f"{' '.join(path)}: its subcommands are not a required group"
        commands = {id(child) for child in group.choices.values()}  # an alias names the same parser
        helped = [choice.help for choice in group._choices_actions]
        assert len(helped) == len(commands) and all(helped), f"{' '.join(path)}: a command lacks a help line"


def test_dcvla_help_prints_plain_text(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: dcvla") and "``" not in out
    assert "exit codes" in out.lower()  # the epilog tells what the codes mean
