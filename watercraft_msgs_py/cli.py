"""The ``watercraft`` command: one entry point for people and scripts.

Each subcommand lives in the package that owns it and is registered here through a
``register(subparsers)`` function, so adding a command never means editing a big switch.
Registration must stay cheap: heavy imports (rclpy, OpenCV) happen inside the handlers.
"""

import argparse
import importlib
import sys

# Modules that provide ``register(subparsers)``; each adds its own subcommands.
COMMAND_MODULES = (
    'watercraft_msgs_py.bag_cli',       # bag info | play | record
    'watercraft_msgs_py.run_cli',       # run
    'watercraft_vision.cli',            # detect, eval
    'watercraft_vision.replay',         # replay
    'watercraft_vision.replay_cli',     # bench
    'watercraft_control.cli',           # sim compass | steppers | shore, calibrate
)


class CommandError(Exception):
    """A user-facing failure: printed as ``watercraft: error: <message>``, exit status 2."""


def build_parser():
    parser = argparse.ArgumentParser(
        prog='watercraft',
        description='Vision and control for a small robotic watercraft (ROS 2 Jazzy).')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND')
    register_modules(COMMAND_MODULES, subparsers)
    return parser


def register_modules(module_names, subparsers):
    """Import each module and let it add its subcommands (``module.register(subparsers)``)."""
    for module_name in module_names:
        importlib.import_module(module_name).register(subparsers)


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'handler', None):
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        status = args.handler(args)
    except CommandError as exc:
        print(f'watercraft: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0 if status is None else int(status)


if __name__ == '__main__':
    # Under `python -m` this file runs as __main__, a second copy of the module: use the
    # importable one so subcommands' CommandError is the class caught in main().
    from watercraft_msgs_py.cli import main as _main
    sys.exit(_main())
