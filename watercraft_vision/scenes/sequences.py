"""Sequences of synthetic frames: one world over time, a boat that moves and turns."""

import math

import numpy as np

from watercraft_msgs_py.frames import heading_deg_to_enu_yaw
from watercraft_vision.scenes.objects import ObstacleSpec
from watercraft_vision.scenes.objects import random_obstacles
from watercraft_vision.scenes.render import make_camera
from watercraft_vision.scenes.render import render
from watercraft_vision.scenes.world import make_world


def turn_profile(start_deg, end_deg, t_start_s, t_end_s):
    """Heading (deg) as a smooth function of time for a turn from start to end.

    A raised-cosine ramp between ``t_start_s`` and ``t_end_s`` (zero yaw rate at both
    ends); the short way round. Returns a callable ``heading_deg(t_s)``.
    """
    delta = (end_deg - start_deg + 180.0) % 360.0 - 180.0

    def heading(t):
        x = np.clip((t - t_start_s) / max(t_end_s - t_start_s, 1e-9), 0.0, 1.0)
        return (start_deg + delta * 0.5 * (1 - math.cos(math.pi * x))) % 360.0

    return heading


def make_sequence(seed, n_frames=10, fps=5.0, width=640, height=480, heading_profile=None,
                  speed_mps=0.0, roll_amp_deg=1.5, pitch_amp_deg=0.8, **kwargs):
    """Frames of one world over time: moving waves and obstacles, a boat that turns.

    Parameters
    ----------
    heading_profile : callable, optional
        ``heading_deg(t_s)``; default a constant ``kwargs['heading_deg']`` (0).
    speed_mps : float
        Boat speed along its heading (the camera moves).
    roll_amp_deg, pitch_amp_deg : float
        Amplitude of the boat's gentle rolling and pitching in the waves (sinusoids of
        periods 3.1 s and 2.3 s with a phase from the seed).
    **kwargs
        As ``make_scene``; obstacles' ``velocity_enu`` moves them.

    Returns
    -------
    list of Scene
        ``truth['time_s']`` = i / fps; each truth is exact for its own frame.
    """
    kw = dict(kwargs)
    camera = kw.pop('camera', None) or make_camera(
        width, height, kw.pop('hfov_deg', 60.0), kw.pop('k1', -0.04), kw.pop('k2', 0.0))
    cam_h = float(kw.pop('camera_height_m', 1.5))
    heading0 = float(kw.pop('heading_deg', 0.0))
    roll0 = float(kw.pop('roll_deg', 0.0))
    pitch0 = float(kw.pop('pitch_deg', 0.0))
    profile = heading_profile or (lambda t: heading0)
    obstacles = kw.pop('obstacles', ())
    if isinstance(obstacles, (int, np.integer)):
        obstacles = random_obstacles(np.random.default_rng([int(seed), 7]), int(obstacles),
                                     math.degrees(camera.horizontal_fov_rad))
    world = make_world(seed, obstacles=obstacles, heading_deg=profile(0.0),
                        camera_height_m=cam_h, **kw)
    phase = np.random.default_rng([int(seed), 11]).uniform(0, 2 * math.pi, 2)
    scenes = []
    pos = np.zeros(2)
    substeps = 20
    t_prev = 0.0
    for i in range(int(n_frames)):
        t = i / float(fps)
        # integrate the boat's position along its (changing) heading
        for j in range(substeps):
            ts = t_prev + (t - t_prev) * (j + 0.5) / substeps
            yaw = heading_deg_to_enu_yaw(profile(ts))
            pos += speed_mps * (t - t_prev) / substeps * np.array([math.cos(yaw),
                                                                   math.sin(yaw)])
        t_prev = t
        roll = math.radians(roll0 + roll_amp_deg * math.sin(2 * math.pi * t / 3.1 + phase[0]))
        pitch = math.radians(pitch0 + pitch_amp_deg * math.sin(2 * math.pi * t / 2.3
                                                                + phase[1]))
        scenes.append(render(world, camera, heading_deg=profile(t), roll_rad=roll,
                             pitch_rad=pitch, camera_height_m=cam_h,
                             boat_position_enu=(pos[0], pos[1]), time_s=t))
    return scenes


def crossing_turn_sequence(seed, n_frames=12, fps=5.0, width=640, height=480,
                           start_heading_deg=40.0, turn_deg=20.0, **kwargs):
    """The turn while an obstacle crosses: the boat turns to starboard by ``turn_deg``
    while a motor boat crosses its bow from starboard to port, 45 m ahead.

    Returns
    -------
    (scenes, heading_profile)
        The frames (see ``make_sequence``) and the ``heading_deg(t)`` callable, so the
        compass stream of a bag can be sampled from the same profile.
    """
    duration = (n_frames - 1) / fps
    profile = turn_profile(start_heading_deg, start_heading_deg + turn_deg,
                           0.1 * duration, 0.9 * duration)
    # The crossing boat starts 12 degrees to starboard and moves to port across the bow.
    yaw_bow = heading_deg_to_enu_yaw(start_heading_deg)
    port = np.array([-math.sin(yaw_bow), math.cos(yaw_bow)])
    speed = kwargs.pop('crossing_speed_mps', 3.0)
    crossing = ObstacleSpec(kind='boat', bearing_rad=math.radians(-12.0), range_m=45.0,
                            velocity_enu=tuple(speed * port), style=0)
    extra = list(kwargs.pop('obstacles', ()))
    scenes = make_sequence(seed, n_frames=n_frames, fps=fps, width=width, height=height,
                           heading_profile=profile, obstacles=[crossing] + extra, **kwargs)
    return scenes, profile
