"""Control subcommands of ``watercraft``: ``sim compass|steppers|shore`` and ``calibrate``.

Each simulator or tool module provides ``register(subparsers)``; modules not written yet are
skipped, so this file needs no edit when one is added to the tuples below.
"""

import importlib

SIM_MODULES = (
    'watercraft_control.sim.compass_sim',    # sim compass
    'watercraft_control.sim.stepper_sim',    # sim steppers
    'watercraft_control.sim.shore_sim',      # sim shore
)
TOOL_MODULES = (
    'watercraft_control.calibrate',          # calibrate
    'watercraft_control.teleop',             # teleop
)


def _register_all(module_names, subparsers):
    for module_name in module_names:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        module.register(subparsers)


def register(subparsers):
    sim = subparsers.add_parser(
        'sim', help='simulated devices on pseudo-terminals (compass, steppers, shore)')
    sim_sub = sim.add_subparsers(dest='sim_device', metavar='DEVICE')
    sim.set_defaults(handler=lambda args: sim.print_help() or 2)
    _register_all(SIM_MODULES, sim_sub)
    _register_all(TOOL_MODULES, subparsers)
