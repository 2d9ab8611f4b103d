"""Control subcommands of ``watercraft``: ``sim compass|steppers|shore`` and ``calibrate``.

Each simulator or tool module provides ``register(subparsers)``; adding one is a line in the
tuples below.
"""

from watercraft_msgs_py.cli import register_modules

SIM_MODULES = (
    'watercraft_control.sim.compass_sim',    # sim compass
    'watercraft_control.sim.stepper_sim',    # sim steppers
    'watercraft_control.sim.shore_sim',      # sim shore
)
TOOL_MODULES = (
    'watercraft_control.calibrate',          # calibrate
    'watercraft_control.teleop',             # teleop
)


def register(subparsers):
    sim = subparsers.add_parser(
        'sim', help='simulated devices on pseudo-terminals (compass, steppers, shore)')
    sim_sub = sim.add_subparsers(dest='sim_device', metavar='DEVICE')
    sim.set_defaults(handler=lambda args: sim.print_help() or 2)
    register_modules(SIM_MODULES, sim_sub)
    register_modules(TOOL_MODULES, subparsers)
