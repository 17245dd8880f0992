"""A quiet, headless gym-duckietown Simulator, and placing the robot at a chosen pose."""

import contextlib
import io
import logging
import math
import os

import numpy as np

from .camera_model import RANDOMISED_CAMERA_KEYS, with_true_camera  # noqa: F401 (re-exported)

FRAME_RATE = 30
CAMERA_WIDTH = 640
CAMERA_HEIGHT = 480

_gym = None


def gym_module():
    """Import gym_duckietown once, without its import-time chatter.

    gym_duckietown prints pyglet's options on import and gym 0.26 prints a deprecation banner on
    stderr; both are swallowed (and shown if the import fails). gym_duckietown sets
    pyglet.options['headless'] = True on Linux: an EGL surfaceless context (Mesa llvmpipe), no
    DISPLAY or Xvfb needed.
    """
    global _gym
    if _gym is None:
        out, err = io.StringIO(), io.StringIO()
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                import pyglet
                # pyglet checks glGetError after every GL call by default (about 1600 calls a
                # frame here): ~10 % of a step. Must be set before pyglet.gl is imported.
                pyglet.options["debug_gl"] = False
                import gym_duckietown.simulator as sim  # noqa: F401
                import gym_duckietown.graphics as graphics  # noqa: F401
        except Exception:
            os.write(2, (out.getvalue() + err.getvalue()).encode())
            raise
        quiet_logs()
        _gym = sim
    return _gym


def quiet_logs():
    # The gym logs every invalid pose at DEBUG (several lines a step once off the road), which
    # costs time and floods the console.
    for name in list(logging.root.manager.loggerDict) + ["gym-duckietown", "duckietown_world"]:
        logging.getLogger(name).setLevel(logging.WARNING)
    logging.getLogger().setLevel(logging.WARNING)


def make_env(map_name, seed=0, domain_rand=False, max_steps=10**7,
             width=CAMERA_WIDTH, height=CAMERA_HEIGHT):
    """The Simulator the tools use: wheel duties in, 640x480 RGB frames out, 30 Hz, no lens
    distortion. `domain_rand` randomises lighting, colours, textures, camera pose and the
    horizon per reset (seeded by env.seed)."""
    sim = gym_module()
    with contextlib.redirect_stdout(io.StringIO()):
        env = sim.Simulator(
            map_name=map_name,
            seed=seed,
            domain_rand=domain_rand,
            distortion=False,
            max_steps=max_steps,
            camera_width=width,
            camera_height=height,
            frame_rate=FRAME_RATE,
        )
    quiet_logs()
    return env


def heading_to_gym_angle(tangent, heading_left_rad):
    """Gym `cur_angle` of a robot pointing `heading_left_rad` to the LEFT of the lane tangent.

    The gym's direction vector is (cos a, 0, -sin a) (x east, z south): `a` grows
    counter-clockwise seen from above, so a left turn adds to it.
    """
    return math.atan2(-tangent[2], tangent[0]) + heading_left_rad


def left_vector(tangent):
    """Unit vector to the left of a lane tangent (x, 0, z), on the floor."""
    # right = tangent x up = (-tz, 0, tx); left = -right.
    return np.array([tangent[2], 0.0, -tangent[0]])


def reset_at(env, pos, angle, seed):
    """env.reset() with the robot placed at (pos, angle) instead of a random spawn.

    Uses the gym's own mechanism (`user_tile_start` + `start_pose`), so reset initialises the
    dynamics (DB18 nominal, 0.15 s delay, zero speed) at this pose and renders the first frame;
    with domain randomisation the rest of the reset is randomised from `seed`.
    """
    ts = env.road_tile_size
    i, j = int(math.floor(pos[0] / ts)), int(math.floor(pos[2] / ts))
    env.user_tile_start = (i, j)
    env.start_pose = [[float(pos[0] - i * ts), 0.0, float(pos[2] - j * ts)], float(angle)]
    env.seed(seed)
    with contextlib.redirect_stdout(io.StringIO()):
        obs = env.reset()
    return obs


def camera_geometry(env):
    """The camera of the current episode (domain randomisation perturbs it per reset)."""
    sim = gym_module()
    return {
        "height_m": float(env.cam_height),
        "pitch_deg": float(env.cam_angle[0]),
        "fov_y_deg": float(env.cam_fov_y),
        "forward_m": float(sim.CAMERA_FORWARD_DIST),
    }
