"""The gym's camera as ducklane configures it, and what a camera other than the configured one
does to the floor ducklane sees. Standard library only.

- `with_camera` / `with_true_camera`: a ducklane config with its `[camera]` keys rewritten, for
  the ablations that tell perception the randomised camera.
- `effective_pitch_deg`: the pitch that makes a straight lane's two markings parallel on the
  floor when a camera of another pitch and field of view is seen through the configured one.
  It is what ducklane's online pitch correction (`src/vision/pitch.rs`) measures, so it says
  where that correction should settle in a randomised episode.

The camera is a pinhole: `height_m` above the floor, `forward_m` ahead of the axle, pitched
`pitch_deg` down, square pixels with the vertical field of view `fov_y_deg` (as the gym's
gluPerspective), principal point at the image centre.
"""

import math

# The `[camera]` keys of a ducklane config that domain randomisation perturbs, and the key of
# `camera_geometry` each takes.
RANDOMISED_CAMERA_KEYS = {"mount_height_m": "height_m", "pitch_deg": "pitch_deg",
                          "vertical_fov_deg": "fov_y_deg"}
# The config keys of the camera's pose and lens, and the geometry key each gives.
CONFIG_CAMERA_KEYS = dict(RANDOMISED_CAMERA_KEYS, forward_offset_m="forward_m")

# The straight lane the effective pitch is measured on: two markings this far either side of
# the robot, seen this far ahead [m] (ducklane's region of interest on the gym's camera).
HALF_SEPARATION_M = 0.11
NEAR_M, FAR_M, POINTS = 0.15, 0.5, 30


def _camera_lines(config_text):
    """(line, key, value) per line of `config_text`; key and value (text, comment stripped)
    set for `key = value` lines of `[camera]`, else None."""
    section = None
    for line in config_text.splitlines(keepends=True):
        stripped = line.split("#", 1)[0].strip()
        if stripped.startswith("["):
            section = stripped.strip("[] \t")
        if section == "camera" and "=" in stripped:
            key, value = (part.strip() for part in stripped.split("=", 1))
            yield line, key, value
        else:
            yield line, None, None


def with_camera(config_text, values, name="config", purpose="to set"):
    """`config_text` (a ducklane TOML config) with the `[camera]` keys of `values` set to them;
    nothing else changes. Every key must be in the file's `[camera]` table, one `key = value`
    per line; a missing one is an error naming it."""
    out, seen = [], set()
    for line, key, _ in _camera_lines(config_text):
        if key in values and key not in seen:
            seen.add(key)
            line = f"{key} = {values[key]!r}\n"
        out.append(line)
    missing = [k for k in values if k not in seen]
    if missing:
        raise ValueError(f"{name}: [camera] has no {', '.join(missing)} {purpose}")
    return "".join(out)


def with_true_camera(config_text, geometry, name="config"):
    """`config_text` with its `[camera]` height, pitch and vertical field of view set to
    `geometry` (`gymenv.camera_geometry` of an episode, or a truth frame's camera)."""
    values = {k: geometry[g] for k, g in RANDOMISED_CAMERA_KEYS.items()}
    return with_camera(config_text, values, name, "to set to the true camera")


def config_camera(config_text, name="config"):
    """The camera geometry (keys as `gymenv.camera_geometry`) that `config_text` configures."""
    found = {}
    for _, key, value in _camera_lines(config_text):
        if key in CONFIG_CAMERA_KEYS and key not in found:
            try:
                found[key] = float(value)
            except ValueError:
                raise ValueError(f"{name}: [camera] {key} = {value!r} is not a number") from None
    missing = [k for k in CONFIG_CAMERA_KEYS if k not in found]
    if missing:
        raise ValueError(f"{name}: [camera] has no {', '.join(missing)}")
    return {g: found[k] for k, g in CONFIG_CAMERA_KEYS.items()}


def _focal(camera):
    """Focal length in units of half the image height."""
    return 1.0 / math.tan(math.radians(camera["fov_y_deg"]) / 2.0)


def project(camera, x, y):
    """Floor point (x ahead, y left) [m] -> normalised image point (right, down), or None
    behind the camera."""
    p = math.radians(camera["pitch_deg"])
    fx, fz = x - camera["forward_m"], -camera["height_m"]
    depth = fx * math.cos(p) - fz * math.sin(p)
    down = -(fx * math.sin(p) + fz * math.cos(p))
    if depth <= 1e-9:
        return None
    f = _focal(camera)
    return -f * y / depth, f * down / depth


def unproject(camera, u, v):
    """Normalised image point -> floor point (x ahead, y left) [m], or None above the horizon."""
    p = math.radians(camera["pitch_deg"])
    f = _focal(camera)
    left, down = -u / f, v / f
    dx = math.cos(p) - down * math.sin(p)
    dz = -math.sin(p) - down * math.cos(p)
    if dz >= -1e-9:
        return None
    s = camera["height_m"] / -dz
    return camera["forward_m"] + s * dx, s * left


def _slope(points):
    n = len(points)
    mx = sum(x for x, _ in points) / n
    my = sum(y for _, y in points) / n
    sxx = sum((x - mx) ** 2 for x, _ in points)
    return sum((x - mx) * (y - my) for x, y in points) / sxx


def marking_spread(true, model):
    """How much faster the left marking of a straight lane moves left than the right one, per
    metre ahead, when what camera `true` sees is put on the floor through camera `model`
    (0 for parallel markings); infinite when `model` puts a point above its horizon (the
    markings diverge without bound)."""
    slopes = []
    for side in (HALF_SEPARATION_M, -HALF_SEPARATION_M):
        seen = []
        for i in range(POINTS):
            x = NEAR_M + (FAR_M - NEAR_M) * i / (POINTS - 1)
            uv = project(true, x, side)
            if uv is None:
                raise ValueError(f"camera {true} does not see {x:.2f} m ahead")
            floor = unproject(model, *uv)
            if floor is None:
                return math.inf
            seen.append(floor)
        slopes.append(_slope(seen))
    return slopes[0] - slopes[1]


def effective_pitch_deg(true, nominal, search_deg=10.0):
    """The pitch of camera `nominal` (its other values kept) that sees camera `true`'s straight
    lane with parallel markings [deg]: bisection, the spread falling as the pitch grows."""
    def spread(d):
        return marking_spread(true, dict(nominal, pitch_deg=nominal["pitch_deg"] + d))
    lo, hi = -search_deg, search_deg
    if spread(lo) < 0 or spread(hi) > 0:
        raise ValueError(f"no pitch within ±{search_deg}° of {nominal['pitch_deg']}° makes "
                         f"camera {true}'s markings parallel")
    for _ in range(60):
        mid = (lo + hi) / 2
        if spread(mid) > 0:
            lo = mid
        else:
            hi = mid
    return nominal["pitch_deg"] + (lo + hi) / 2
