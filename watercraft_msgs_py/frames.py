"""REP 103 conversions, done once, in one place.

Compass heading: degrees clockwise from north, in [0, 360).  ENU yaw: radians
counter-clockwise from east, in (-pi, pi].  Relative bearing of an obstacle in the camera
body frame: radians, positive to the left of the bow (REP 103: x forward, y left).
"""

import math


def wrap_deg_360(deg):
    """Wrap degrees into [0, 360)."""
    wrapped = math.fmod(float(deg), 360.0)
    if wrapped < 0.0:
        wrapped += 360.0
    return 0.0 if wrapped >= 360.0 else wrapped


def wrap_pi(rad):
    """Wrap radians into (-pi, pi]."""
    wrapped = math.fmod(float(rad) + math.pi, 2.0 * math.pi)
    if wrapped <= 0.0:
        wrapped += 2.0 * math.pi
    return wrapped - math.pi


def heading_deg_to_enu_yaw(heading_deg):
    """Compass heading (deg, clockwise from north) to ENU yaw (rad, CCW from east)."""
    return wrap_pi(math.pi / 2.0 - math.radians(heading_deg))


def enu_yaw_to_heading_deg(yaw_rad):
    """ENU yaw (rad) to compass heading (deg, clockwise from north, [0, 360))."""
    return wrap_deg_360(90.0 - math.degrees(yaw_rad))


def bearing_from_north_deg(heading_deg, relative_bearing_rad):
    """Bearing from north (deg, clockwise) of a target seen at ``relative_bearing_rad``.

    The relative bearing is REP 103 (left positive), so a target to port (positive) has a
    bearing from north smaller than the heading.
    """
    return wrap_deg_360(heading_deg - math.degrees(relative_bearing_rad))


def enu_yaw_of_target(heading_deg, relative_bearing_rad):
    """ENU yaw (rad) of the direction to a target at ``relative_bearing_rad`` from the bow."""
    return wrap_pi(heading_deg_to_enu_yaw(heading_deg) + relative_bearing_rad)


def yaw_to_quaternion(yaw_rad):
    """(x, y, z, w) of a rotation by ``yaw_rad`` about z."""
    half = 0.5 * float(yaw_rad)
    return (0.0, 0.0, math.sin(half), math.cos(half))


def quaternion_to_yaw(x, y, z, w):
    """Yaw (rad) of a quaternion (rotation about z assumed dominant)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
