"""The environment every test, CI run and demo uses, so DDS stays on this machine.

``isolated_ros_env()`` returns the variables to set: discovery limited to
localhost, a ROS_DOMAIN_ID of the run's own, the Fast DDS profile for large images, a
temporary ROS_LOG_DIR and AMENT_PREFIX_PATH that includes the running venv.
"""

import os
import random
import sys
import tempfile

LAN_OPT_IN = 'WATERCRAFT_DDS_LAN'
DISCOVERY_RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'


def apply_discovery_default(environ=None):
    """Keep DDS on this host unless the user chose otherwise; returns the range in force.

    The boat's graph must not be reachable from its LAN (DDS has no authentication here:
    the PyPI Fast DDS has no security plugins), so every node process and ``watercraft``
    command sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` before rclpy starts, unless the
    variable is already set (an explicit choice) or ``WATERCRAFT_DDS_LAN=1`` opts in to
    ROS's own default (the subnet: only on a trusted LAN).
    """
    env = os.environ if environ is None else environ
    if env.get(LAN_OPT_IN) == '1' or env.get(DISCOVERY_RANGE):
        return env.get(DISCOVERY_RANGE) or 'SUBNET'
    env[DISCOVERY_RANGE] = 'LOCALHOST'
    return 'LOCALHOST'


def isolated_ros_env(base=None, domain_id=None, log_dir=None):
    """Return a copy of ``base`` (default ``os.environ``) with the isolation variables set.

    Variables already set by the caller (ROS_DOMAIN_ID, ROS_LOG_DIR, the Fast DDS profile)
    are kept, except ROS_AUTOMATIC_DISCOVERY_RANGE which is always LOCALHOST.
    """
    env = dict(os.environ if base is None else base)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    elif not env.get('ROS_DOMAIN_ID'):
        env['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 100))
    if log_dir is not None:
        env['ROS_LOG_DIR'] = str(log_dir)
    elif not env.get('ROS_LOG_DIR'):
        env['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='watercraft_roslog_')
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        env['AMENT_PREFIX_PATH'] = os.pathsep.join([sys.prefix] + prefixes)
    if not env.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
        try:
            from watercraft_msgs_py.paths import default_fastdds_profile
            env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(default_fastdds_profile())
        except FileNotFoundError:
            pass
    return env


def apply_isolated_ros_env(**kwargs):
    """Set the isolation variables in this process (before rclpy is initialised)."""
    env = isolated_ros_env(**kwargs)
    os.environ.update(env)
    return env
