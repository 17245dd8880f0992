"""What drives the robot: ducklane over the pipe, or a privileged pure-pursuit baseline."""

import math
import os
import tempfile

import numpy as np

from . import lanes as lanes_mod
from .gymenv import camera_geometry, with_true_camera
from .pipe import DucklanePipe

FRAME_NS = 1e9 / 30

# The gym's DB18 model in steady state (duckietown_world pwm_dynamics, get_DB18_nominal):
# v = 0.3 (uR + uL) and w = 3.75 (uR - uL); measured: 0.600 m/s per unit duty, 3.75 rad/s per
# unit of (right - left) duty after the 0.2 s / 0.25 s first-order responses have settled.
GYM_V_PER_DUTY = 0.6
GYM_W_PER_DIFF = 3.75


class DucklaneController:
    name = "ducklane"

    def __init__(self, binary, config=None, record_every=None, true_camera=False):
        """`record_every`: with a trace folder, record each episode's cycles to
        `ducklane.dlog` there, keeping every Nth frame's pixels. `true_camera`: an ablation,
        not a result: each episode's config carries the camera that domain randomisation
        drew (height, pitch, field of view), so perception projects with the true geometry."""
        if not os.path.isfile(binary) or not os.access(binary, os.X_OK):
            raise FileNotFoundError(f"ducklane binary not found or not executable: {binary}")
        if true_camera and not config:
            raise ValueError("the true camera needs a --config whose [camera] it rewrites")
        self.binary = binary
        self.config = config
        self.record_every = record_every
        self.true_camera = true_camera
        self.pipe = None
        self._config_dir = None

    def start(self, env, lanemap, start, episode_dir=None):
        log = report = record = None
        if episode_dir:
            log = os.path.join(episode_dir, "ducklane.log")
            report = os.path.join(episode_dir, "ducklane-report.json")
            if self.record_every:
                record = (os.path.join(episode_dir, "ducklane.dlog"), self.record_every)
        config = self.config
        if self.true_camera:
            with open(self.config) as f:
                text = with_true_camera(f.read(), camera_geometry(env), self.config)
            folder = episode_dir
            if folder is None:
                self._config_dir = tempfile.TemporaryDirectory(prefix="ducklane-gym-camera-")
                folder = self._config_dir.name
            config = os.path.join(folder, "true-camera.toml")
            with open(config, "w") as f:
                f.write(text)
        self.pipe = DucklanePipe(self.binary, config, log_path=log, report_path=report,
                                 record=record)

    def act(self, env, obs, step):
        return self.pipe.command(step, round(step * FRAME_NS), obs)

    def finish(self):
        code = self.pipe.close()
        info = {"exit_code": code, "log": self.pipe.log_path if self.pipe._tmp is None else None}
        rep = self.pipe.report()
        if rep is not None:
            info["report"] = _report_summary(rep)
        if code != 0:
            info["log_tail"] = self.pipe.log_tail()
        self.pipe.cleanup()
        if self._config_dir is not None:
            self._config_dir.cleanup()
            self._config_dir = None
        return info


def _report_summary(rep):
    """The counters of ducklane's JSON report and what its perception learned of the camera and
    the road (the stage histograms are left out: in lockstep on the frames' virtual clock they
    measure nothing)."""
    if not isinstance(rep, dict):
        return {}
    out = {k: v for k, v in rep.items() if isinstance(v, (int, float, str, bool)) or v is None}
    for key in ("counters", "adaptation"):
        if isinstance(rep.get(key), dict):
            out[key] = rep[key]
    return out


class PurePursuitController:
    """A privileged baseline: it reads the true pose (env.cur_pos/cur_angle) and follows the
    right-lane centre curves of the lane graph (straight on at intersections, else right, else
    left), steering at a look-ahead point `lookahead_m` ahead along the lane,
    w = 2 v sin(alpha) / L (pure pursuit), at constant speed `speed_mps`. The duties come
    from the gym's own steady-state gains, so no calibration error either."""

    name = "purepursuit"
    RANK = {"straight": 0, "right": 1, "left": 2}

    def __init__(self, speed_mps=0.3, lookahead_m=0.25):
        self.v = speed_mps
        self.lookahead = lookahead_m

    def start(self, env, lanemap, start, episode_dir=None):
        self.m = lanemap
        self.lane = start.lane

    def _next(self, lane):
        if not lane.successors:
            return None
        return self.m.lanes[min(lane.successors, key=lambda k: self.RANK[self.m.lanes[k].turn])]

    def act(self, env, obs, step):
        pos, angle = np.asarray(env.cur_pos, dtype=float), float(env.cur_angle)
        ts = self.m.ts
        ij = (int(math.floor(pos[0] / ts)), int(math.floor(pos[2] / ts)))
        if ij != self.lane.tile:
            nxt = self._next(self.lane)
            if nxt is not None and nxt.tile == ij:
                self.lane = nxt
            else:  # off the planned route: the lane of this tile along the heading
                best = None
                for lane in self.m.by_tile.get(ij, []):
                    dist, ang, *_ = lanes_mod.lane_pose_on(lane.cps, pos, angle)
                    key = (abs(ang) > math.pi / 2, abs(dist))
                    if best is None or key < best[0]:
                        best = (key, lane)
                if best is None:
                    return 0.0, 0.0
                self.lane = best[1]
        t = lanes_mod.closest_t(self.lane.cps, pos)
        target = self._ahead(self.lane, t, self.lookahead)
        d = target - pos
        heading = np.array([math.cos(angle), 0.0, -math.sin(angle)])
        left = np.array([heading[2], 0.0, -heading[0]])
        ahead, lateral = float(np.dot(d, heading)), float(np.dot(d, left))
        alpha = math.atan2(lateral, ahead)
        dist = math.hypot(ahead, lateral)
        omega = 2.0 * self.v * math.sin(alpha) / max(dist, 1e-3)
        left_duty = self.v / GYM_V_PER_DUTY - omega / (2 * GYM_W_PER_DIFF)
        right_duty = self.v / GYM_V_PER_DUTY + omega / (2 * GYM_W_PER_DIFF)
        return float(np.clip(left_duty, -1, 1)), float(np.clip(right_duty, -1, 1))

    def _ahead(self, lane, t, length):
        """The point `length` metres along the lane graph from parameter t of `lane`."""
        ts_ = np.linspace(t, 1.0, 24)
        prev = lanes_mod.bezier_points(lane.cps, t)
        for _ in range(4):
            pts = lanes_mod.bezier_points(lane.cps, ts_)
            for p in pts[1:]:
                length -= float(np.linalg.norm(p - prev))
                prev = p
                if length <= 0:
                    return p
            lane = self._next(lane)
            if lane is None:
                return prev
            ts_ = np.linspace(0.0, 1.0, 24)
        return prev

    def finish(self):
        return {}
