"""The map's lanes: the gym's right-lane Bezier curves per tile, a lane graph, map analysis,
seeded start poses and the lane tracker that scores a run.

A *lane* is one of the gym's right-lane centre curves (`tile["curves"]`, built by
`Simulator._get_curve`): 2 per straight or curve tile (one per travel direction), 6 on a 3-way
and 12 on a 4-way intersection (each entry: straight on, left, right, where they exist). A lane
starts on one edge of its tile and ends on another; the lane graph links a lane to the lanes of
the neighbouring tile that start where it ends.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from . import convention

INTERSECTION_KINDS = ("3way_left", "3way_right", "4way")
EDGES = ("N", "E", "S", "W")
OPPOSITE = {"N": "S", "S": "N", "E": "W", "W": "E"}
# Tile step across an edge (di, dj): i grows east (x), j grows south (z).
STEP = {"N": (0, -1), "S": (0, 1), "E": (1, 0), "W": (-1, 0)}
ENTRY_EDGE = {(1, 0): "W", (-1, 0): "E", (0, 1): "N", (0, -1): "S"}

# ------------------------------------------------------------------------------------ Beziers

_T = np.linspace(0.0, 1.0, 65)


def bezier_points(cps, t):
    t = np.asarray(t, dtype=float)[..., None]
    return ((1 - t) ** 3) * cps[0] + 3 * t * ((1 - t) ** 2) * cps[1] \
        + 3 * (t ** 2) * (1 - t) * cps[2] + (t ** 3) * cps[3]


def bezier_tangent(cps, t):
    d = 3 * ((1 - t) ** 2) * (cps[1] - cps[0]) + 6 * (1 - t) * t * (cps[2] - cps[1]) \
        + 3 * (t ** 2) * (cps[3] - cps[2])
    return d / np.linalg.norm(d)


def arc_length(cps, t0=0.0, t1=1.0, pieces=256):
    """Length of the curve `cps` on the floor between parameters t0 and t1 [m], as a polyline
    of `pieces` chords."""
    pts = bezier_points(cps, np.linspace(t0, t1, pieces + 1))
    return float(np.sum(np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 2]))))


def closest_t(cps, pos):
    """Parameter of the point of the curve closest to `pos` (to ~1e-6; the gym's own
    `bezier_closest` bisects on the end points' distances and can be off on curves)."""
    pts = bezier_points(cps, _T)
    d2 = ((pts[:, 0] - pos[0]) ** 2) + ((pts[:, 2] - pos[2]) ** 2)
    k = int(np.argmin(d2))
    lo, hi = _T[max(k - 1, 0)], _T[min(k + 1, len(_T) - 1)]
    f = lambda t: float(np.sum((bezier_points(cps, t)[[0, 2]] - pos[[0, 2]]) ** 2))
    g = (math.sqrt(5) - 1) / 2
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(30):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return (a + b) / 2


def lane_pose_on(cps, pos, angle):
    """Lane pose of a robot at (pos, gym angle) relative to one lane curve, computed exactly as
    `Simulator.get_lane_pos2` does (gym signs: dist > 0 right of the curve, angle > 0 heading
    right) but with an accurate closest point. Returns (dist, angle_rad, point, tangent, t)."""
    pos = np.asarray(pos, dtype=float)
    t = closest_t(cps, pos)
    point = bezier_points(cps, t)
    tangent = bezier_tangent(cps, t)
    right = np.array([-tangent[2], 0.0, tangent[0]])  # tangent x up
    dist = float(np.dot(pos - point, right))
    dirv = np.array([math.cos(angle), 0.0, -math.sin(angle)])
    dot = float(np.clip(np.dot(dirv, tangent), -1.0, 1.0))
    ang = math.acos(dot)
    if np.dot(dirv, right) < 0:
        ang = -ang
    return dist, ang, point, tangent, t


# ---------------------------------------------------------------------------------- the lanes


@dataclass
class Lane:
    index: int  # global index in LaneMap.lanes
    tile: tuple  # (i, j)
    tile_kind: str
    curve: int  # index in tile["curves"]
    cps: np.ndarray  # (4, 3)
    start_edge: str
    end_edge: str
    turn: str  # "straight", "left", "right"
    radius_m: float  # 0 for straight
    successors: list = field(default_factory=list)
    predecessors: list = field(default_factory=list)


def _edge_of(p, tile, ts, eps=1e-3):
    u = p[0] / ts - tile[0]
    w = p[2] / ts - tile[1]
    if abs(u) < eps:
        return "W"
    if abs(u - 1) < eps:
        return "E"
    if abs(w) < eps:
        return "N"
    if abs(w - 1) < eps:
        return "S"
    return None


class LaneMap:
    """All lanes of a loaded Simulator's map, linked into a graph."""

    def __init__(self, env):
        self.env = env
        self.ts = float(env.road_tile_size)
        self.width, self.height = env.grid_width, env.grid_height
        self.lanes = []
        self.by_tile = {}
        self.tile_kind = {}
        for tile in env.drivable_tiles:
            ij = tuple(tile["coords"])
            self.tile_kind[ij] = tile["kind"]
            self.by_tile[ij] = []
            for c, cps in enumerate(tile["curves"]):
                cps = np.array(cps, dtype=float)
                t0, t1 = bezier_tangent(cps, 0.0), bezier_tangent(cps, 1.0)
                cross = t0[0] * t1[2] - t0[2] * t1[0]  # < 0: left turn (x east, z south)
                turn = "straight" if abs(cross) < 0.5 else ("left" if cross < 0 else "right")
                chord = float(np.linalg.norm(cps[3] - cps[0]))
                lane = Lane(
                    index=len(self.lanes), tile=ij, tile_kind=tile["kind"], curve=c, cps=cps,
                    start_edge=_edge_of(cps[0], ij, self.ts), end_edge=_edge_of(cps[3], ij, self.ts),
                    turn=turn, radius_m=0.0 if turn == "straight" else chord / math.sqrt(2),
                )
                self.lanes.append(lane)
                self.by_tile[ij].append(lane)
        for lane in self.lanes:
            if lane.end_edge is None:
                continue
            di, dj = STEP[lane.end_edge]
            nxt = (lane.tile[0] + di, lane.tile[1] + dj)
            for other in self.by_tile.get(nxt, []):
                if other.start_edge == OPPOSITE[lane.end_edge] and \
                        np.linalg.norm(other.cps[0] - lane.cps[3]) < 0.02:
                    lane.successors.append(other.index)
                    other.predecessors.append(lane.index)

    def is_intersection(self, ij):
        return self.tile_kind.get(ij, "") in INTERSECTION_KINDS

    def tile_class(self, ij):
        """'straight', 'curve' or 'intersection' (None off the road)."""
        kind = self.tile_kind.get(ij)
        if kind is None:
            return None
        if kind in INTERSECTION_KINDS:
            return "intersection"
        return "curve" if kind.startswith("curve") else "straight"

    # ------------------------------------------------------------------------------ analysis

    def analyse(self):
        """What kind of map this is, for lane following."""
        dead_ends = [l for l in self.lanes if not l.successors]
        unreachable = [l for l in self.lanes if not l.predecessors]
        sccs = _sccs(len(self.lanes), [l.successors for l in self.lanes])
        kinds = {}
        for k in self.tile_kind.values():
            kinds[k] = kinds.get(k, 0) + 1
        n3 = kinds.get("3way_left", 0) + kinds.get("3way_right", 0)
        n4 = kinds.get("4way", 0)
        # Objects (duckies, cones, robots, signs, traffic lights) whose centre is within 0.12 m
        # of a lane centre: in the way of a lane follower (signs at tile corners are not).
        in_lanes = 0
        for obj in getattr(self.env, "objects", []):
            p = np.array(obj.pos, dtype=float)
            ij = (int(math.floor(p[0] / self.ts)), int(math.floor(p[2] / self.ts)))
            if any(abs(lane_pose_on(l.cps, p, 0.0)[0]) < 0.12 for l in self.by_tile.get(ij, [])):
                in_lanes += 1
        biggest = max((len(s) for s in sccs), default=0)
        return {
            "drivable_tiles": len(self.tile_kind),
            "tile_kinds": kinds,
            "lanes": len(self.lanes),
            "dead_end_lanes": len(dead_ends),
            "lanes_without_entry": len(unreachable),
            "lane_components": len(sccs),
            "largest_component_lanes": biggest,
            "three_way": n3,
            "four_way": n4,
            "objects_in_lanes": in_lanes,
            # Lane following can go on for ever: every lane leads somewhere and is reached.
            "closed": len(dead_ends) == 0 and len(unreachable) == 0 and len(self.lanes) > 0,
            "loop_without_intersections": len(dead_ends) == 0 and len(unreachable) == 0
            and n3 + n4 == 0 and len(self.lanes) > 0,
        }

    # ------------------------------------------------------------------------- start poses

    def start_kind(self, lane):
        """The stratum of a start lane (on a straight or curve tile; None on intersections):

        * 'curve_left'  a left-hand curve of the right lane: the outer, wide one (radius
                        0.7 tile = 0.41 m);
        * 'curve_right' a right-hand curve: the inner, tight one (0.3 tile = 0.18 m);
        * 'near_intersection' a straight whose next or previous tile along the lane is a
                        3-way/4-way intersection;
        * 'straight'    any other straight.
        """
        if lane.tile_kind in INTERSECTION_KINDS:
            return None
        if lane.turn == "left":
            return "curve_left"
        if lane.turn == "right":
            return "curve_right"
        for e in (lane.start_edge, lane.end_edge):
            if e is None:
                continue
            di, dj = STEP[e]
            if self.is_intersection((lane.tile[0] + di, lane.tile[1] + dj)):
                return "near_intersection"
        return "straight"

    def travel_direction(self, lane, steps=400):
        """Which way the lane is driven.

        On a map without intersections: 'ccw' or 'cw', the way round the loop (seen from above,
        north up), from the sign of the area enclosed by the path that follows the lane graph
        from this lane until it comes back (None at a dead end). On a map with intersections
        "the way round" depends on the turns taken, so: 'fwd' for the lane that drives the
        way the map file orients the tile (curve 0 of a straight or curve tile: e.g.
        `straight/W` is driven westwards), 'rev' for the other one.
        """
        if any(self.is_intersection(t) for t in self.tile_kind):
            if lane.tile_kind in INTERSECTION_KINDS:
                return None
            return "fwd" if lane.curve == 0 else "rev"
        rank = {"straight": 0, "right": 1, "left": 2}
        pts, cur = [], lane
        for _ in range(steps):
            pts.append(bezier_points(cur.cps, 0.5))
            if not cur.successors:
                return None
            cur = self.lanes[min(cur.successors, key=lambda k: rank[self.lanes[k].turn])]
            if cur.index == lane.index:
                break
        p = np.array(pts)
        x, y = p[:, 0], -p[:, 2]  # y north
        area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        return "ccw" if area > 0 else "cw"

    def start_candidates(self):
        """Every start lane with its (kind, direction) stratum."""
        out = []
        for lane in self.lanes:
            kind = self.start_kind(lane)
            if kind is None or not lane.successors or not lane.predecessors:
                continue
            out.append((kind, self.travel_direction(lane) or "-", lane))
        return out

    def start_poses(self, runs, seed, offset_m=0.03, heading_deg=10.0):
        """`runs` start poses, deterministic from `seed`, stratified by kind.

        The kinds present on the map are taken in the order near_intersection, curve_left,
        curve_right, straight; run r takes kind r mod K, so the first K runs cover every kind
        (3 runs on a map with intersections: next to an intersection, which is a straight, and
        both curve radii). The travel directions (`travel_direction`, two per map) alternate
        from run to run, starting with a seeded one: run r asks for direction
        (r + (r // K if K is even else 0)) mod 2, so consecutive runs drive opposite ways and
        every kind gets both directions within 2K runs; a kind that has lanes of one direction
        only uses that one. The lane is drawn uniformly among the stratum's lanes. The robot is
        put on the lane at curve parameter t ~ U(0.3, 0.7), offset ~ U(-offset_m, +offset_m)
        from the lane centre and heading ~ U(-heading_deg, +heading_deg) from the lane direction
        (ducklane convention, left positive); a pose the gym calls invalid is redrawn.
        """
        rng = np.random.default_rng([int(seed), 0x5EED])
        strata = {}
        for kind, direction, lane in self.start_candidates():
            strata.setdefault(kind, {}).setdefault(direction, []).append(lane)
        order = ["near_intersection", "curve_left", "curve_right", "straight"]
        kinds = [k for k in order if k in strata]
        if not kinds:
            raise ValueError("no straight or curve tile with a lane that continues both ways")
        all_dirs = sorted({d for k in kinds for d in strata[k]})
        if len(all_dirs) > 1 and rng.integers(2):
            all_dirs.reverse()
        K = len(kinds)
        starts = []
        for r in range(runs):
            kind = kinds[r % K]
            want = all_dirs[(r + (r // K if K % 2 == 0 else 0)) % len(all_dirs)]
            direction = want if want in strata[kind] else sorted(strata[kind])[0]
            pool = strata[kind][direction]
            for _attempt in range(100):
                lane = pool[int(rng.integers(len(pool)))]
                t = float(rng.uniform(0.3, 0.7))
                off = float(rng.uniform(-offset_m, offset_m))
                head = math.radians(float(rng.uniform(-heading_deg, heading_deg)))
                pos, angle = self.pose_on_lane(lane, t, off, head)
                if self.env._valid_pose(pos, angle, safety_factor=1.0):
                    break
            starts.append(StartPose(run=r, kind=kind, direction=direction, lane=lane, t=t,
                                    offset_m=off, heading_rad=head, pos=pos, angle=angle))
        return starts

    def pose_on_lane(self, lane, t, offset_m, heading_rad):
        """Gym (pos, angle) of a robot `offset_m` left of the lane at parameter t, heading
        `heading_rad` left of the lane direction (ducklane convention)."""
        from .gymenv import heading_to_gym_angle, left_vector
        point = bezier_points(lane.cps, t)
        tangent = bezier_tangent(lane.cps, t)
        pos = point + offset_m * left_vector(tangent)
        pos[1] = 0.0
        return pos, heading_to_gym_angle(tangent, heading_rad)


@dataclass
class StartPose:
    run: int
    kind: str
    direction: str
    lane: Lane
    t: float
    offset_m: float
    heading_rad: float
    pos: np.ndarray
    angle: float

    def describe(self):
        return f"{self.kind}/{self.direction} tile {self.lane.tile[0]},{self.lane.tile[1]}"


def _sccs(n, succ):
    """Strongly connected components (iterative Tarjan)."""
    index, low, on, stack, out = [None] * n, [0] * n, [False] * n, [], []
    counter = 0
    for root in range(n):
        if index[root] is not None:
            continue
        work = [(root, 0)]
        while work:
            v, pi = work.pop()
            if pi == 0:
                index[v] = low[v] = counter
                counter += 1
                stack.append(v)
                on[v] = True
            recurse = False
            for k in range(pi, len(succ[v])):
                w = succ[v][k]
                if index[w] is None:
                    work.append((v, k + 1))
                    work.append((w, 0))
                    recurse = True
                    break
                elif on[w]:
                    low[v] = min(low[v], index[w])
            if recurse:
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on[w] = False
                    comp.append(w)
                    if w == v:
                        break
                out.append(comp)
            if work:
                u, _ = work[-1]
                low[u] = min(low[u], low[v])
    return out


# ----------------------------------------------------------------------------- lane tracker


@dataclass
class TrackedPose:
    tile: tuple
    on_road: bool  # centre on a drivable tile
    on_route: bool  # entered this tile through an edge where a lane of the route starts
    lane: object  # the Lane the pose is measured against (None off the road)
    dist_m: float  # gym convention
    angle_rad: float  # gym convention
    offset_m: float  # ducklane convention
    heading_rad: float  # ducklane convention
    tangent: object
    in_lane: bool


class LaneTracker:
    """Which lane the robot is supposed to be in, and its pose relative to that lane.

    The gym's `get_lane_pos2` takes, on every tile, the curve whose chord points most along the
    robot's *current* heading: a robot driving the wrong way, or in the oncoming lane, is
    measured against the other direction's lane and looks fine. The tracker instead keeps the
    route: it starts on the start lane; on entering a tile through edge E, the robot's lane is
    one of the lanes that start on E (on a straight or curve tile exactly one; on an
    intersection one per exit, any of which may be taken: the robot is in lane while it is in
    lane for one of them, and is measured against the closest of those every step).
    Heading more than 90 deg off that lane is wrong-way, and an entry through an edge where no
    lane starts (sideways, or from a U-turn at a tile border) is off route: both out of lane.
    """

    def __init__(self, lanemap):
        self.m = lanemap
        self.tile = None
        self.candidates = []
        self.on_route = True

    def reset(self, lane):
        self.tile = lane.tile
        self.candidates = [lane]
        self.on_route = True

    def update(self, pos, angle):
        ts = self.m.ts
        ij = (int(math.floor(pos[0] / ts)), int(math.floor(pos[2] / ts)))
        if ij != self.tile:
            step = (ij[0] - self.tile[0], ij[1] - self.tile[1]) if self.tile else None
            edge = ENTRY_EDGE.get(step)
            lanes = self.m.by_tile.get(ij, [])
            cands = [l for l in lanes if edge is not None and l.start_edge == edge]
            self.on_route = bool(cands)
            self.candidates = cands if cands else list(lanes)
            self.tile = ij
        if not self.candidates:
            return TrackedPose(ij, False, False, None, math.nan, math.nan, math.nan, math.nan,
                               None, False)
        best = None
        for lane in self.candidates:
            dist, ang, _point, tangent, _t = lane_pose_on(lane.cps, pos, angle)
            if not self.on_route:
                # Lost the route: measure like the gym (the lane along the heading) for the
                # trace; the pose counts as out of lane anyway.
                key = (abs(ang) > math.pi / 2, abs(dist))
            else:
                # On an intersection any exit is allowed: in lane if in lane for one of the
                # lanes from the entry edge; among those (or, if none, among all) the closest,
                # 0.1 m of lateral offset weighing as much as 1 rad of heading, so a robot
                # going straight on is not measured against a turn it happens to be near.
                off, head = convention.gym_to_ducklane(dist, ang)
                key = (not convention.in_lane(off, head), abs(dist) + 0.1 * abs(ang))
            if best is None or key < best[0]:
                best = (key, lane, dist, ang, tangent)
        _, lane, dist, ang, tangent = best
        offset, heading = convention.gym_to_ducklane(dist, ang)
        ok = self.on_route and convention.in_lane(offset, heading)
        return TrackedPose(ij, True, self.on_route, lane, dist, ang, offset, heading, tangent, ok)
