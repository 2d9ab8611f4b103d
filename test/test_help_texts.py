"""Every subcommand's help is plain text: no reST markup from the docstrings."""

import argparse

from watercraft_vision.tools.cli import build_parser


def _all_parsers(parser, path=('watercraft',)):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _all_parsers(sub, path + (name,))


def test_no_double_backticks_in_any_help():
    offenders = []
    for path, parser in _all_parsers(build_parser()):
        text = parser.format_help()
        if '``' in text:
            line = next(line for line in text.splitlines() if '``' in line)
            offenders.append(f'{" ".join(path)}: {line.strip()}')
    assert offenders == []
    assert len(list(_all_parsers(build_parser()))) > 10
