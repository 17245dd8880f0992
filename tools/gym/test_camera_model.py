#!/usr/bin/env python3
"""The gym camera model (`ducklane_gym.camera_model`): projection round trips, the effective
pitch of cameras whose answer is known, and reading a config's camera. Needs no gym:
`python tools/gym/test_camera_model.py`.
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from ducklane_gym.camera_model import (  # noqa: E402
    config_camera, effective_pitch_deg, marking_spread, project, unproject, with_camera)

NOMINAL = {"height_m": 0.108, "pitch_deg": 19.15, "fov_y_deg": 75.0, "forward_m": 0.066}


def test_a_floor_point_projects_and_comes_back():
    for x, y in [(0.2, 0.0), (0.45, 0.12), (0.3, -0.2)]:
        bx, by = unproject(NOMINAL, *project(NOMINAL, x, y))
        assert abs(bx - x) < 1e-12 and abs(by - y) < 1e-12, (x, y, bx, by)


def test_the_configured_camera_sees_parallel_markings():
    assert abs(marking_spread(NOMINAL, NOMINAL)) < 1e-12
    assert abs(effective_pitch_deg(NOMINAL, NOMINAL) - 19.15) < 1e-9


def test_a_pitch_error_alone_is_its_own_effective_pitch_at_any_height():
    true = dict(NOMINAL, pitch_deg=21.0, height_m=0.1)
    assert abs(effective_pitch_deg(true, NOMINAL) - 21.0) < 1e-6


def test_a_wider_field_of_view_reads_as_a_camera_looking_less_far_down():
    wide = dict(NOMINAL, fov_y_deg=88.0)
    narrow = dict(NOMINAL, fov_y_deg=62.0)
    assert effective_pitch_deg(wide, NOMINAL) < 19.15 - 1.0
    assert effective_pitch_deg(narrow, NOMINAL) > 19.15 + 1.0
    # A steep, narrow camera: the search passes pitches that put the far floor above the
    # configured camera's horizon.
    steep = {"height_m": 0.1057, "pitch_deg": 21.523, "fov_y_deg": 63.908, "forward_m": 0.066}
    assert 19.15 + 3.0 < effective_pitch_deg(steep, NOMINAL) < 19.15 + 9.0
    # Looking further down than configured, the markings diverge on the floor.
    assert marking_spread(dict(NOMINAL, pitch_deg=21.0), NOMINAL) > 0


def test_a_config_camera_is_read_and_rewritten_with_comments_after_the_header():
    text = "[camera] # the gym's\nmount_height_m = 0.108\npitch_deg = 19.15 # nominal\n" \
           "vertical_fov_deg = 75.0\nforward_offset_m = 0.066\n[sim]\npitch_deg = 3\n"
    assert config_camera(text) == NOMINAL
    out = with_camera(text, {"pitch_deg": 17.5})
    assert "pitch_deg = 17.5\nvertical" in out and out.endswith("pitch_deg = 3\n"), out


def test_a_missing_or_bad_camera_key_is_an_error_naming_it():
    for text, message in [("[camera]\npitch_deg = 19\n",
                           "my.toml: [camera] has no mount_height_m, vertical_fov_deg, "
                           "forward_offset_m"),
                          ("[camera]\nmount_height_m = 0.1\npitch_deg = low\n",
                           "my.toml: [camera] pitch_deg = 'low' is not a number")]:
        try:
            config_camera(text, "my.toml")
        except ValueError as e:
            assert str(e) == message, e
        else:
            raise AssertionError(f"no error for {text!r}")


if __name__ == "__main__":
    for name, fn in list(globals().items()):
        if name.startswith("test_"):
            fn()
            print(f"ok {name}")
