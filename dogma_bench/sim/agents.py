"""Road users: routes, motion, stopping and starting, entering and leaving, no collisions.

Every agent follows a route (a smoothed polyline resampled every ``PATH_STEP`` metres) with a
longitudinal speed controller: it accelerates toward its cruising speed, brakes for a
scheduled stop (a pedestrian pausing at a waypoint, a car yielding) and for anything in its
way ahead, and never moves into a pose that overlaps another agent, the ego vehicle or static
structure (a hard check every step, so overlaps cannot happen whatever the controller does).
Pedestrians cross anywhere on walkable ground between the building fronts; cars keep to the
lanes and turn into the side street; cyclists do either. An agent blocked for longer than its
patience plans a new route. Agents spawn at the scene's edges or out of doorways and are
removed when their route ends, so the population stays near the recipe's counts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
import shapely
from shapely.geometry import LineString, Polygon
from shapely.prepared import prep

from dogma_bench import detmath, detrandom
from dogma_bench.conventions import CLASSES
from dogma_bench.geometry import fillet_path, rects_overlap, resample_path
from dogma_bench.sim.layout import StaticWorld
from dogma_bench.sim.recipe import AgentClassRecipe, AgentsRecipe

__all__ = ["Agent", "Crowd", "CLASSES", "Dynamics", "DYNAMICS"]

PATH_STEP = 0.1  # m between route samples
CONTACT_MARGIN = 0.1  # m: agents keep at least this gap to each other and to structure
OCCLUDER_KINDS = ("parked_car", "kiosk", "column", "wall")  # what a route may cross behind
OCCLUDER_REACH = (3.0, 15.0)  # m: how near to and far from the ego such an occluder stands


@dataclass(frozen=True)
class Dynamics:
    """Longitudinal behaviour of one class (m/s², m, s)."""

    accel: float
    decel: float  # comfortable braking
    hard_decel: float  # emergency braking
    gap: float  # distance kept to an obstacle ahead
    turn_radius: float  # fillet radius of route corners
    patience: float  # blocked this long -> plan a new route (inf: wait)


DYNAMICS = {
    "pedestrian": Dynamics(accel=1.0, decel=1.5, hard_decel=4.0, gap=0.4, turn_radius=0.8, patience=2.5),
    "cyclist": Dynamics(accel=1.5, decel=2.5, hard_decel=6.0, gap=1.0, turn_radius=3.0, patience=4.0),
    "car": Dynamics(accel=2.0, decel=3.0, hard_decel=8.0, gap=1.5, turn_radius=5.0, patience=np.inf),
}


@dataclass
class Agent:
    """One road user on its route. Positions in metres (world frame), speeds in m/s."""

    track_id: int
    cls: str
    width: float
    length: float
    cruise_speed: float
    path: np.ndarray  # [M, 2] samples every PATH_STEP metres
    heading: np.ndarray  # [M] unwrapped direction of travel, radians
    free_roaming: bool  # plans its own routes (pedestrians, some cyclists) vs keeps to lanes
    s: float = 0.0
    speed: float = 0.0
    stops: list[tuple[float, float]] = field(default_factory=list)  # (arc length, seconds)
    wait: float = 0.0
    blocked: float = 0.0
    is_ego: bool = False
    _cache: np.ndarray | None = field(default=None, repr=False)
    _cache_s: float = field(default=-1.0, repr=False)
    _pose: tuple | None = field(default=None, repr=False)  # (s, path, pose at s)

    @property
    def length_of_route(self) -> float:
        return (len(self.path) - 1) * PATH_STEP

    def pose_at(self, s: float) -> tuple[float, float, float]:
        f = min(max(s / PATH_STEP, 0.0), len(self.path) - 1.0)
        i = min(int(f), len(self.path) - 2)
        t = f - i
        x = self.path[i, 0] * (1 - t) + self.path[i + 1, 0] * t
        y = self.path[i, 1] * (1 - t) + self.path[i + 1, 1] * t
        h = self.heading[i] * (1 - t) + self.heading[i + 1] * t
        return float(x), float(y), float(h)

    def pose(self) -> tuple[float, float, float]:
        """The pose at the current arc length (cached until the agent moves or changes route:
        every other agent's pose is asked for in each agent's collision checks)."""
        cached = self._pose
        if cached is None or cached[0] != self.s or cached[1] is not self.path:
            cached = self._pose = (self.s, self.path, self.pose_at(self.s))
        return cached[2]

    def corners_at(self, s: float, grow: float = 0.0) -> np.ndarray:
        x, y, h = self.pose_at(s)
        return _corners(x, y, self.width + 2 * grow, self.length + 2 * grow, h)

    def corners(self) -> np.ndarray:
        """Corners ``[4, 2]`` at the current arc length (cached until the agent moves)."""
        if self._cache_s != self.s or self._cache is None:
            self._cache = self.corners_at(self.s)
            self._cache_s = self.s
        return self._cache

    def corners_along(self, s: np.ndarray, grow: float = 0.0) -> np.ndarray:
        """Corners ``[K, 4, 2]`` at several arc lengths along the route."""
        f = np.clip(np.asarray(s, dtype=np.float64) / PATH_STEP, 0.0, len(self.path) - 1.0)
        out = np.empty((len(f), 4, 2))
        _corners_along(np.ascontiguousarray(self.path, dtype=np.float64), np.ascontiguousarray(self.heading, dtype=np.float64), f,
                       self.width + 2 * grow, self.length + 2 * grow, out)
        return out

    def velocity(self) -> tuple[float, float]:
        _, _, h = self.pose()
        s, c = detmath.sincos(h)
        return self.speed * c, self.speed * s


@numba.njit(cache=True)
def _interp_samples(f: float, values: np.ndarray) -> float:
    """``np.interp(f, arange(len(values)), values)`` for ``0 <= f <= len - 1``, as NumPy computes it
    (a sample itself where ``f`` is whole; else ``slope * (f - j) + values[j]``, the slope over a
    step of 1 being the difference of the samples)."""
    last = values.shape[0] - 1
    if f >= last:
        return values[last]
    j = int(f)
    if f == j:
        return values[j]
    slope = values[j + 1] - values[j]
    return slope * (f - j) + values[j]


@numba.njit(cache=True)
def _corners_along(path, heading, f, width, length, out):
    """``box_corners`` of the poses at route positions ``f`` (in samples): compiled, since the
    simulator asks for a few of them ~50 times per frame, where NumPy's per-call cost was most of
    the time. Each value is the one ``np.interp`` and ``box_corners`` give (the same operations in
    the same order, no fused multiply-add; tests/test_world.py compares them)."""
    hl, hw = length / 2.0, width / 2.0
    along = (hl, hl, -hl, -hl)
    across = (-hw, hw, hw, -hw)
    for k in range(f.shape[0]):
        x = _interp_samples(f[k], path[:, 0])
        y = _interp_samples(f[k], path[:, 1])
        sn, cs = detmath.nb_sincos(_interp_samples(f[k], heading))
        for c in range(4):
            out[k, c, 0] = x + along[c] * cs - across[c] * sn
            out[k, c, 1] = y + along[c] * sn + across[c] * cs


def _distance(p: np.ndarray, q: np.ndarray) -> float:
    """Euclidean distance of two points ``[2]`` in metres (not ``np.linalg.norm``: a BLAS dot, whose
    kernels differ by CPU)."""
    dx, dy = p[0] - q[0], p[1] - q[1]
    return float(np.sqrt(dx * dx + dy * dy))


def _dot2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products of the 2-vectors ``a`` (``[..., 2]``) with ``b`` (``[2]`` or ``[..., 2]``),
    written out (``@`` is a BLAS call whose kernels differ by CPU)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _corners(x: float, y: float, width: float, length: float, yaw: float) -> np.ndarray:
    """``box_corners`` for one box, without array broadcasting (the simulator's hot path)."""
    s, c = detmath.nb_sincos(yaw)
    hl, hw = length / 2.0, width / 2.0
    ax, ay = hl * c, hl * s  # half length along the heading
    bx, by = -hw * s, hw * c  # half width across it
    return np.array([[x + ax - bx, y + ay - by], [x + ax + bx, y + ay + by], [x - ax + bx, y - ay + by], [x - ax - bx, y - ay - by]])


def route_arrays(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A polyline as route samples every ``PATH_STEP`` m and their unwrapped headings."""
    xy, _, heading = resample_path(points, PATH_STEP)
    return xy, np.unwrap(heading)


class _Positions:
    """Centres ``[N, 2]`` and corners ``[N, 4, 2]`` of a population, row ``i`` for agent ``i``."""

    def __init__(self, agents: list[Agent]):
        self.rows = {id(a): i for i, a in enumerate(agents)}
        self.centres = np.empty((len(agents), 2))
        self.corners = np.empty((len(agents), 4, 2))
        for i, agent in enumerate(agents):
            self.refresh(i, agent)

    def refresh(self, i: int, agent: Agent) -> None:
        x, y, _ = agent.pose()
        self.centres[i] = x, y
        self.corners[i] = agent.corners()

    def near(self, agent: Agent, x: float, y: float, reach: float) -> np.ndarray:
        """The corners of every other agent with ``|dx|, |dy| < reach`` of ``(x, y)``."""
        close = (np.abs(self.centres[:, 0] - x) < reach) & (np.abs(self.centres[:, 1] - y) < reach)
        me = self.rows.get(id(agent))
        if me is not None:
            close[me] = False
        return self.corners[np.flatnonzero(close)]


class Crowd:
    """All agents of a scene and the rules that move them. Deterministic given ``rng``."""

    def __init__(self, world: StaticWorld, agents: AgentsRecipe, rng: np.random.Generator, dt: float, ego_corners: np.ndarray | None):
        self.world = world
        self.recipe = agents
        self.rng = rng
        self.dt = dt
        self.agents: list[Agent] = []
        self.next_id = 0
        street = world.street
        self.H = street.half_size
        obstacles = [Polygon(p) for p in world.polygons]
        if ego_corners is not None:  # the parked ego is an obstacle like any other
            obstacles.append(Polygon(ego_corners))
        self.static_union = shapely.union_all(obstacles) if obstacles else shapely.Polygon()
        self.static_prepared = prep(self.static_union.buffer(CONTACT_MARGIN))
        self._planning_cache: dict[float, object] = {}
        self.lane_routes = self._lane_routes()
        self.entries = self._walk_entries()
        self.ego_xy = np.asarray(ego_corners, dtype=np.float64).mean(axis=0) if ego_corners is not None else None
        self.occluders = [p for p, kind in zip(world.polygons, world.kinds) if kind in OCCLUDER_KINDS]
        self._around: _Positions | None = None  # every agent's place during a step (see step)

    # --- routes ---------------------------------------------------------------------------

    def _lane_routes(self) -> list[np.ndarray]:
        s = self.world.street
        far = self.H + 8.0
        E, W = s.eastbound_y, s.westbound_y
        routes = [np.array([[-far, E], [far, E]]), np.array([[far, W], [-far, W]])]
        if s.cross_x is not None:
            up = s.cross_x + s.lane_width / 2  # northbound lane of the side street
            down = s.cross_x - s.lane_width / 2  # southbound lane
            routes += [
                np.array([[-far, E], [up, E], [up, far]]),
                np.array([[far, W], [up, W], [up, far]]),
                np.array([[down, far], [down, W], [-far, W]]),
                np.array([[down, far], [down, E], [far, E]]),
            ]
        return routes

    def _walk_entries(self) -> list[tuple[float, float]]:
        """Where pedestrians appear and vanish: scene edges on the sidewalks, doorways, side street."""
        s = self.world.street
        carriage = s.carriageway_half_width
        out = []
        for x in (-self.H - 3.0, self.H + 3.0):
            out.append((x, 0.5 * (carriage + s.north_front)))
            out.append((x, 0.5 * (-carriage + s.south_front)))
        out += [d for d in s.doorways if abs(d[0]) < self.H - 1.0]
        if s.cross_x is not None:
            out.append((s.cross_x, self.H + 3.0))
        return out

    def _obstacles(self, clearance: float):
        key = round(clearance, 2)
        if key not in self._planning_cache:
            self._planning_cache[key] = prep(self.static_union.buffer(key))
        return self._planning_cache[key]

    def _clear(self, points: np.ndarray, clearance: float) -> bool:
        return not self._obstacles(clearance).intersects(LineString(points))

    def _random_walk_point(self) -> np.ndarray:
        s = self.world.street
        x = self.rng.uniform(-self.H + 1.0, self.H - 1.0)
        y = self.rng.uniform(s.south_front + 0.5, s.north_front - 0.5)
        return np.array([x, y])

    def _walkable(self, q: np.ndarray, radius: float) -> bool:
        s = self.world.street
        return (abs(q[0]) < self.H - 1.0 and s.south_front + 0.5 < q[1] < s.north_front - 0.5
                and not self._obstacles(radius).intersects(shapely.Point(q)))

    def _ego_position(self) -> np.ndarray | None:
        for a in self.agents:
            if a.is_ego:
                return np.array(a.pose()[:2])
        return self.ego_xy

    def _behind_occluder(self, start: np.ndarray, radius: float, tries: int = 4) -> list[np.ndarray] | None:
        """Two waypoints that cross the shadow of one occluder (:data:`OCCLUDER_KINDS`, standing
        within :data:`OCCLUDER_REACH` of the ego; one of the three nearest ``start``) on its far side
        as seen from the ego, the one nearer ``start`` first; None when ``tries`` draws found no
        walkable such crossing reachable in a straight line from ``start``."""
        ego = self._ego_position()
        if ego is None or not self.occluders:
            return None
        near = [p for p in self.occluders if OCCLUDER_REACH[0] <= _distance(p.mean(axis=0), ego) <= OCCLUDER_REACH[1]]
        if not near:
            return None
        # one of the three nearest to the walker, so that it gets there within a sequence
        order = np.argsort([_distance(p.mean(axis=0), start) for p in near], kind="stable")
        for _ in range(tries):
            poly = near[int(order[int(self.rng.integers(min(3, len(near))))])]
            c = poly.mean(axis=0)
            u = (c - ego) / _distance(c, ego)
            v = np.array([-u[1], u[0]])
            # along the occluder's long side unless that points at the ego: walkers pass behind a
            # row of parked cars along the row
            edges = np.roll(poly, -1, axis=0) - poly
            longest = edges[int(np.argmax(_dot2(edges, edges)))]
            longest = longest / float(np.sqrt(_dot2(longest, longest)))
            if abs(_dot2(longest, u)) < 0.7:
                v = longest
            depth = float(_dot2(poly - c, u).max())
            half_span = float(np.abs(_dot2(poly - c, v)).max())
            behind = c + u * (depth + radius + float(self.rng.uniform(0.5, 2.5)))
            reach = half_span + radius + float(self.rng.uniform(1.0, 3.5))
            # each end pulled in toward the shadow until it stands on walkable ground
            ends = []
            for sign in (-1.0, 1.0):
                q = next((behind + sign * v * reach * f for f in (1.0, 0.7, 0.45) if self._walkable(behind + sign * v * reach * f, radius)), None)
                ends.append(q)
            a, b = ends
            if a is None or b is None:
                continue
            if _distance(b, start) < _distance(a, start):
                a, b = b, a
            if self._clear(np.stack([start, a]), radius) and self._clear(np.stack([a, b]), radius):
                return [a, b]
        return None

    def _free_route(self, start: np.ndarray, cls: str, radius: float, class_recipe: AgentClassRecipe):
        """A walkable route start -> waypoints -> an exit, every leg clear of structure. With the
        class's ``behind_occluders`` chance the waypoints cross behind one to three occluders (seen
        from the ego) instead of being drawn anywhere."""
        dyn = DYNAMICS[cls]
        points = [np.asarray(start, dtype=np.float64)]
        behind = None
        if class_recipe.behind_occluders > 0 and self.rng.random() < class_recipe.behind_occluders:
            behind = self._behind_occluder(points[0], radius)
        if behind is not None:
            points += behind
            for _ in range(int(self.rng.integers(0, 3))):  # up to two more crossings behind other occluders
                more = self._behind_occluder(points[-1], radius)
                if more is not None:
                    points += more
        else:
            for _ in range(int(self.rng.integers(1, 4))):
                for _attempt in range(25):
                    q = self._random_walk_point()
                    if _distance(q, points[-1]) > 3.0 and self._clear(np.stack([points[-1], q]), radius):
                        points.append(q)
                        break
        exits = self.rng.permutation(len(self.entries))
        for e in exits:
            q = np.asarray(self.entries[e], dtype=np.float64)
            if _distance(q, points[-1]) > 3.0 and self._clear(np.stack([points[-1], q]), radius):
                points.append(q)
                break
        else:
            return None
        raw = np.stack(points)
        smooth = fillet_path(raw, dyn.turn_radius)
        route = smooth if self._clear(smooth, radius) else raw
        path, heading = route_arrays(route)
        # a pause at each interior waypoint, with the class's probability
        stops = []
        for wp in raw[1:-1]:
            if self.rng.random() < class_recipe.stop_probability:
                i = int(np.argmin(np.linalg.norm(path - wp, axis=1)))
                stops.append((i * PATH_STEP, float(class_recipe.stop_duration.sample(self.rng))))
        return path, heading, sorted(stops)

    def _lane_route(self, cls: str, class_recipe: AgentClassRecipe):
        route = self.lane_routes[int(self.rng.integers(len(self.lane_routes)))]
        if cls == "cyclist":  # keep right, about a metre from the lane centre
            route = np.asarray(LineString(route).offset_curve(-0.9).coords)
        path, heading = route_arrays(fillet_path(route, DYNAMICS[cls].turn_radius))
        stops = []
        if self.rng.random() < class_recipe.stop_probability:
            inside = np.flatnonzero(np.all(np.abs(path) < 0.6 * self.H, axis=1))
            if len(inside):
                i = int(self.rng.choice(inside))
                stops.append((i * PATH_STEP, float(class_recipe.stop_duration.sample(self.rng))))
        return path, heading, stops

    # --- population -----------------------------------------------------------------------

    def _new_agent(self, cls: str, initial: bool) -> Agent | None:
        rec: AgentClassRecipe = getattr(self.recipe, cls)
        width = float(rec.width.sample(self.rng))
        length = float(rec.length.sample(self.rng))
        cruise = float(rec.speed.sample(self.rng))
        radius = 0.5 * np.hypot(width, length) + CONTACT_MARGIN
        free = cls == "pedestrian" or (cls == "cyclist" and self.rng.random() < 0.4)
        if free:
            if initial:
                start = self._random_walk_point()
                if self._obstacles(radius).intersects(shapely.Point(start)):
                    return None
            else:
                start = np.asarray(self.entries[int(self.rng.integers(len(self.entries)))], dtype=np.float64)
            planned = self._free_route(start, cls, radius, rec)
            if planned is None:
                return None
            path, heading, stops = planned
        else:
            path, heading, stops = self._lane_route(cls, rec)
        agent = Agent(
            track_id=-1, cls=cls, width=width, length=length, cruise_speed=cruise,
            path=path, heading=heading, free_roaming=free, stops=stops,
        )
        if initial and not free:
            inside = np.flatnonzero(np.all(np.abs(path) < self.H, axis=1))
            agent.s = float(self.rng.choice(inside)) * PATH_STEP if len(inside) else 0.0
            agent.stops = [st for st in agent.stops if st[0] > agent.s]
        agent.speed = cruise if initial else 0.5 * cruise
        if not self._pose_is_free(agent, agent.s, margin=0.3):
            return None
        agent.track_id = self.next_id
        self.next_id += 1
        return agent

    def _add_group(self, leader: Agent) -> int:
        """With the class's ``group_probability``, companions walking beside ``leader`` on routes
        offset sideways by ``group_spacing`` (alternating sides), with its stops and about its speed.
        Where an offset route meets structure the companion parts from the group there and plans a
        route of its own to an exit. A companion that cannot walk at least 3 m beside the leader, or
        whose first pose is not free, is left out. Returns how many joined."""
        rec: AgentClassRecipe = getattr(self.recipe, leader.cls)
        if rec.group_probability <= 0 or self.rng.random() >= rec.group_probability:
            return 0
        companions = int(self.rng.integers(1, rec.group_max))
        spacing = float(rec.group_spacing.sample(self.rng))
        line = LineString(leader.path[int(round(leader.s / PATH_STEP)):])
        added = 0
        for k in range(companions):
            width = float(rec.width.sample(self.rng))
            length = float(rec.length.sample(self.rng))
            cruise = leader.cruise_speed * float(np.clip(detrandom.normal(self.rng, 1.0, 0.03), 0.9, 1.1))
            offset = (1 if k % 2 == 0 else -1) * (k // 2 + 1) * spacing
            if line.length < 3.0:
                break
            curve = line.offset_curve(offset)
            if curve.is_empty or curve.geom_type != "LineString" or len(curve.coords) < 2:
                continue
            radius = 0.5 * np.hypot(width, length) + CONTACT_MARGIN
            path, heading, stops = self._beside(leader, np.asarray(curve.coords), radius, rec)
            if path is None:
                continue
            mate = Agent(track_id=-1, cls=leader.cls, width=width, length=length, cruise_speed=cruise,
                         path=path, heading=heading, free_roaming=True, stops=stops, speed=leader.speed)
            if not self._pose_is_free(mate, 0.0, margin=0.3):
                continue
            mate.track_id = self.next_id
            self.next_id += 1
            self.agents.append(mate)
            added += 1
        return added

    def _beside(self, leader: Agent, points: np.ndarray, radius: float, rec: AgentClassRecipe):
        """A companion's route: the clear part of the offset polyline ``points`` from its start,
        then (if it was cut short) a route of its own to an exit; its stops where the leader's are.
        ``(None, None, None)`` when less than 3 m of it is clear."""
        path, _ = route_arrays(points)
        blocked = self._obstacles(radius)
        step = 5  # test every half metre
        cut = len(path)
        for i in range(0, len(path), step):
            if blocked.intersects(shapely.Point(path[i])):
                cut = max(i - step, 0)
                break
        if cut * PATH_STEP < 3.0:
            return None, None, None
        own = []
        if cut < len(path):
            planned = self._free_route(path[cut], leader.cls, radius, rec)
            if planned is None:
                return None, None, None
            tail, _, tail_stops = planned
            own = [(cut * PATH_STEP + s_stop, seconds) for s_stop, seconds in tail_stops]
            path, heading = route_arrays(np.concatenate([path[:cut], tail]))
        else:
            path, heading = route_arrays(path)
        if not self._clear(path[::step], radius):
            return None, None, None
        stops = []
        for s_stop, seconds in leader.stops:
            p = leader.path[min(int(round(s_stop / PATH_STEP)), len(leader.path) - 1)]
            i = int(np.argmin(np.linalg.norm(path - p, axis=1)))
            if i < cut:
                stops.append((i * PATH_STEP, seconds))
        return path, heading, sorted(stops + own)

    def populate(self) -> None:
        """Place the recipe's counts of agents anywhere along their routes (frame 0); a group
        counts all its walkers."""
        for cls in CLASSES:
            count = getattr(self.recipe, cls).count
            placed = 0
            for _ in range(count):
                if placed >= count:
                    break
                for _attempt in range(20):
                    agent = self._new_agent(cls, initial=True)
                    if agent is not None:
                        self.agents.append(agent)
                        placed += 1 + (self._add_group(agent) if agent.free_roaming else 0)
                        break

    def add_ego(self, path: np.ndarray, heading: np.ndarray, width: float, length: float, speed: float) -> Agent:
        """A moving ego vehicle: an agent of its own (not in the truth), that others avoid."""
        ego = Agent(
            track_id=-1, cls="car", width=width, length=length, cruise_speed=speed,
            path=path, heading=heading, free_roaming=False, speed=speed, is_ego=True,
        )
        self.agents.append(ego)
        return ego

    def _spawn(self) -> None:
        for cls in CLASSES:
            target = getattr(self.recipe, cls).count
            present = sum(1 for a in self.agents if a.cls == cls and not a.is_ego)
            deficit = target - present
            if deficit > 0 and self.rng.random() < min(1.0, deficit * self.dt / 1.5):
                agent = self._new_agent(cls, initial=False)
                if agent is not None:
                    self.agents.append(agent)
                    if agent.free_roaming:
                        self._add_group(agent)

    # --- collision checks -----------------------------------------------------------------

    def _others(self, agent: Agent, reach: float) -> np.ndarray:
        """Corners ``[M, 4, 2]`` of the agents within ``reach`` metres of ``agent``, in population order."""
        x, y, _ = agent.pose()
        around = self._around
        if around is not None:
            return around.near(agent, x, y, reach)
        rows = []
        for other in self.agents:
            if other is agent:
                continue
            ox, oy, _ = other.pose()
            if abs(ox - x) < reach and abs(oy - y) < reach:
                rows.append(other.corners())
        return np.stack(rows) if rows else np.zeros((0, 4, 2))

    def _pose_is_free(self, agent: Agent, s: float, margin: float = CONTACT_MARGIN, me: Agent | None = None) -> bool:
        """Whether ``agent`` at arc length ``s`` is clear of structure and of every other agent
        (``me``, default ``agent``, is the one in the population not to test against)."""
        corners = agent.corners_at(s)
        if self.static_prepared.intersects(Polygon(corners)):
            return False
        others = self._others(me or agent, reach=agent.length + 8.0)
        return not rects_overlap(corners[None], others, margin).any()

    # --- one step ---------------------------------------------------------------------------

    def step(self) -> None:
        """Advance every agent by ``dt`` (in track order, so the result is deterministic)."""
        leaving: list[Agent] = []
        # agents move one after another, each seeing the others where they are now: their places
        # are kept in arrays, each agent's refreshed after its move, so that finding who is near
        # is one array comparison (a loop over the population per check was a quarter of a step)
        self._around = around = _Positions(self.agents)
        try:
            for i, agent in enumerate(self.agents):
                self._move(agent, leaving)
                around.refresh(i, agent)
        finally:
            self._around = None
        for agent in leaving:
            self.agents.remove(agent)
        self._spawn()

    def _move(self, agent: Agent, leaving: list[Agent]) -> None:
        """One agent's move over ``dt``: brake for what is ahead, advance where the pose is free."""
        dt = self.dt
        dyn = DYNAMICS[agent.cls]
        if agent.wait > 0:
            agent.wait = max(0.0, agent.wait - dt)
            agent.speed = 0.0
            return
        target = agent.cruise_speed
        if agent.stops:
            to_stop = agent.stops[0][0] - agent.s
            if to_stop <= 0.05:
                agent.wait = agent.stops.pop(0)[1]
                agent.speed = 0.0
                return
            target = min(target, np.sqrt(2 * dyn.decel * to_stop))
        # brake for whatever is ahead along the route; what is behind the agent's centre is
        # for that one to avoid (else a turning car waits for the cyclist beside its tail)
        look = agent.speed * agent.speed / (2 * dyn.decel) + dyn.gap + agent.speed * dt + 1.0
        others = self._others(agent, reach=look + agent.length + 6.0)
        if len(others):
            x, y, h = agent.pose()
            rel = others.mean(axis=1) - (x, y)
            sin_h, cos_h = detmath.nb_sincos(h)
            others = others[rel[:, 0] * cos_h + rel[:, 1] * sin_h > 0.0]  # no BLAS: its kernels differ by CPU
        if len(others):
            ahead = agent.s + np.arange(1, int(np.ceil(look / 0.5)) + 1) * 0.5
            ahead = ahead[ahead <= agent.length_of_route]
            if len(ahead):
                probes = agent.corners_along(ahead, grow=CONTACT_MARGIN)
                hit = rects_overlap(probes, others).any(axis=1)
                if hit.any():
                    free = ahead[int(np.argmax(hit))] - agent.s - 0.5
                    target = min(target, np.sqrt(2 * dyn.decel * max(free - dyn.gap, 0.0)))
        if target >= agent.speed:
            agent.speed = min(agent.speed + dyn.accel * dt, target)
        else:
            agent.speed = max(agent.speed - dyn.hard_decel * dt, target)
        s_new = min(agent.s + agent.speed * dt, agent.length_of_route)
        if s_new >= agent.length_of_route and not agent.is_ego:
            leaving.append(agent)
            return
        if s_new > agent.s and self._pose_is_free(agent, s_new):
            agent.s = s_new
            agent.blocked = 0.0
        else:
            agent.speed = 0.0
            agent.blocked += dt
            if agent.blocked > dyn.patience and (agent.free_roaming or agent.cls == "cyclist"):
                self._replan(agent)  # a blocked lane cyclist leaves the lane and rides on

    def _replan(self, agent: Agent, tries: int = 8) -> None:
        """Plan a new route from where ``agent`` stands, one whose first metres are free now
        (so that a pedestrian standing in front of a waiting car walks away from it)."""
        x, y, _ = agent.pose()
        radius = 0.5 * np.hypot(agent.width, agent.length) + CONTACT_MARGIN
        rec = getattr(self.recipe, agent.cls)
        others = self._others(agent, reach=agent.length + 8.0)
        agent.blocked = 0.0
        for _ in range(tries):
            planned = self._free_route(np.array([x, y]), agent.cls, radius, rec)
            if planned is None:
                continue
            path, heading, stops = planned
            trial = Agent(
                track_id=agent.track_id, cls=agent.cls, width=agent.width, length=agent.length,
                cruise_speed=agent.cruise_speed, path=path, heading=heading, free_roaming=True,
            )
            # turning on the spot must not swing the box into anything, and the way ahead is open
            if not self._pose_is_free(trial, 0.0, me=agent):
                continue
            ahead = np.arange(0.5, min(2.0 + DYNAMICS[agent.cls].gap, trial.length_of_route), 0.5)
            if len(others) and rects_overlap(trial.corners_along(ahead, grow=CONTACT_MARGIN), others).any():
                continue
            agent.path, agent.heading, agent.stops, agent.s = path, heading, stops, 0.0
            agent.free_roaming = True
            agent._cache = None
            return
