"""The ``watercraft`` command: the one table of its subcommands.

Each subcommand lives in the module that owns it and is added by that module's
``register(subparsers)``; adding a command is one line in ``COMMAND_MODULES``.
"""

import sys

from watercraft_control.tools import cli as control_cli
from watercraft_msgs_py.bag import cli as bag_cli
from watercraft_msgs_py.cli import build_parser as _build_parser
from watercraft_msgs_py.cli import run
from watercraft_vision.tools import bench
from watercraft_vision.tools import detect
from watercraft_vision.tools import evaluate
from watercraft_vision.tools import replay
from watercraft_vision.tools import run as run_cli

COMMAND_MODULES = (
    bag_cli,        # bag info | play | record | recover | bench
    run_cli,        # run
    detect,         # detect
    evaluate,       # eval
    replay,         # replay
    bench,          # bench
    control_cli,    # sim compass | steppers | shore, calibrate, teleop
)

DESCRIPTION = 'Vision and control for a small robotic watercraft (ROS 2 Jazzy).'


def build_parser():
    return _build_parser(COMMAND_MODULES, description=DESCRIPTION)


def main(argv=None):
    return run(build_parser(), argv)


if __name__ == '__main__':
    sys.exit(main())
