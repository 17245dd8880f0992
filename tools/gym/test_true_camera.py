#!/usr/bin/env python3
"""The true-camera ablation's config rewrite (`gymenv.with_true_camera`): the randomised keys of
`[camera]` take the episode's camera, nothing else changes, and a config without them is an
error that names them. Needs no gym: `python tools/gym/test_true_camera.py`.
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from ducklane_gym.gymenv import with_true_camera  # noqa: E402

GEOMETRY = {"height_m": 0.1013, "pitch_deg": 21.5, "fov_y_deg": 66.75, "forward_m": 0.066}


def test_the_randomised_keys_take_the_true_camera_and_nothing_else_changes():
    text = ("# gym\n[camera]\nwidth = 640\nmount_height_m = 0.108\npitch_deg = 19.15  # nominal\n"
            "vertical_fov_deg = 75.0\n\n[sim]\npitch_deg = 3.0\n")
    out = with_true_camera(text, GEOMETRY)
    assert out == ("# gym\n[camera]\nwidth = 640\nmount_height_m = 0.1013\npitch_deg = 21.5\n"
                   "vertical_fov_deg = 66.75\n\n[sim]\npitch_deg = 3.0\n"), out


def test_the_repository_gym_profile_can_be_rewritten():
    path = os.path.join(HERE, "..", "..", "config", "gym.toml")
    with open(path) as f:
        out = with_true_camera(f.read(), GEOMETRY, path)
    assert "pitch_deg = 21.5\n" in out and "vertical_fov_deg = 66.75\n" in out, out


def test_a_config_without_the_keys_is_an_error_naming_them():
    try:
        with_true_camera("[camera]\nwidth = 640\npitch_deg = 19\n", GEOMETRY, "my.toml")
    except ValueError as e:
        assert str(e) == "my.toml: [camera] has no mount_height_m, vertical_fov_deg to set to the true camera", e
    else:
        raise AssertionError("no error")


if __name__ == "__main__":
    for name, fn in list(globals().items()):
        if name.startswith("test_"):
            fn()
            print(f"ok {name}")
