"""Control subcommands of ``watercraft``: ``sim compass|steppers|shore`` and ``calibrate``.

Each simulator or tool module provides ``register(subparsers)``; adding one is a line in the
tuples below.
"""

from watercraft_control.shore import cli as shore_cli
from watercraft_control.sim import compass_sim
from watercraft_control.sim import shore_sim
from watercraft_control.sim import stepper_sim
from watercraft_control.tools import calibrate
from watercraft_control.tools import teleop
from watercraft_msgs_py.cli import register_all

SIM_MODULES = (
    compass_sim,    # sim compass
    stepper_sim,    # sim steppers
    shore_sim,      # sim shore
)
TOOL_MODULES = (
    calibrate,      # calibrate
    teleop,         # teleop
    shore_cli,      # shore, shore keygen
)


def register(subparsers):
    sim = subparsers.add_parser(
        'sim', help='simulated devices on pseudo-terminals (compass, steppers, shore)')
    sim_sub = sim.add_subparsers(dest='sim_device', metavar='DEVICE')
    sim.set_defaults(handler=lambda args: sim.print_help() or 2)
    register_all(SIM_MODULES, sim_sub)
    register_all(TOOL_MODULES, subparsers)
