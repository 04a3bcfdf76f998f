"""The static shared space: street, parking lane, building fronts, walls, parked cars, poles, trees,
and, where a recipe asks for them, cars parked along the curbs, kiosks and advertising columns.

World frame: metres, x east, y north; the parked ego vehicle stands at the origin heading
east in a central parking lane ("standing in the middle of the road on a parking lane", as in
the paper's recordings). One driving lane passes on each side (right-hand traffic: eastbound
to the south, westbound to the north); beyond the lanes lie sidewalks and building fronts with
gaps (alleys and doorways that pedestrians come out of and vanish into). An optional side
street leaves to the north, so cars turn. Every placed object keeps a walkable gap to its
neighbours and stays off the driving lanes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon, box
from shapely.prepared import prep

from dogma_bench import detrandom
from dogma_bench.geometry import box_corners, regular_polygon
from dogma_bench.sim.recipe import SceneRecipe

__all__ = ["StaticWorld", "StreetGeometry", "generate_layout", "PARKING_HALF_WIDTH"]

PARKING_HALF_WIDTH = 1.25  # m, half width of the central parking lane
SIDEWALK_CLEARANCE = 1.0  # m, least gap between two static objects on a sidewalk
CURB_GAP = 0.3  # m between the curb (the driving lane's edge) and a car parked along it


@dataclass(frozen=True)
class StreetGeometry:
    """Where the lanes are, so that agents can plan routes on them (metres)."""

    half_size: float
    lane_width: float
    eastbound_y: float  # centre line of the eastbound (southern) lane
    westbound_y: float  # centre line of the westbound (northern) lane
    north_front: float  # y of the northern building fronts
    south_front: float  # y of the southern building fronts (negative)
    cross_x: float | None  # centre x of the northern side street, None when absent
    doorways: tuple[tuple[float, float], ...]  # points inside gaps of the building rows

    @property
    def carriageway_half_width(self) -> float:
        return PARKING_HALF_WIDTH + self.lane_width


@dataclass
class StaticWorld:
    """Static structure as closed CCW polygons, each with a kind."""

    street: StreetGeometry
    polygons: list[np.ndarray] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)

    def segments(self) -> np.ndarray:
        """All polygon edges ``[S, 4]`` as ``(x0, y0, x1, y1)``."""
        if not self.polygons:
            return np.zeros((0, 4))
        return np.concatenate([np.concatenate([p, np.roll(p, -1, axis=0)], axis=1) for p in self.polygons])

    def union(self):
        return shapely.union_all([Polygon(p) for p in self.polygons]) if self.polygons else shapely.Polygon()


def _ccw(polygon: np.ndarray) -> np.ndarray:
    x, y = polygon[:, 0], polygon[:, 1]
    area2 = np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return polygon if area2 > 0 else polygon[::-1].copy()


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


@dataclass
class _Frame:
    """The street's cross-section drawn for one layout (metres, world frame)."""

    H: float  # half the scene's size
    lane_width: float
    carriage: float  # half the width of the parking lane and both driving lanes
    north_front: float
    south_front: float
    cross_x: float | None  # the side street's centre line, if any
    cross_half: float  # half the side street's width


@dataclass
class _Pieces:
    """The static structure drawn so far: polygons (CCW) with their kinds, and doorways."""

    polygons: list[np.ndarray] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)
    doorways: list[tuple[float, float]] = field(default_factory=list)

    def add(self, polygon: np.ndarray, kind: str) -> None:
        self.polygons.append(polygon)
        self.kinds.append(kind)


def _street_frame(scene: SceneRecipe, rng: np.random.Generator, ego_length: float) -> _Frame:
    """Building setbacks on both sides and where the side street leaves (if the scene has one)."""
    H = scene.half_size
    lw = scene.lane_width
    north_front = float(scene.building_setback.sample(rng))
    south_front = -float(scene.building_setback.sample(rng))
    cross_half = lw + 2.0  # two lanes of the side street plus sidewalks
    # the side street stays clear of the parked ego, so that turning cars never cross it
    cross_lo = ego_length / 2 + lw + 7.0
    cross_hi = min(H - cross_half - 5.0, 25.0)
    cross_x = None
    if scene.cross_street and cross_hi > cross_lo:
        cross_x = float(rng.choice([-1.0, 1.0]) * rng.uniform(cross_lo, cross_hi))
    return _Frame(H, lw, PARKING_HALF_WIDTH + lw, north_front, south_front, cross_x, cross_half)


def _building_fronts(f: _Frame, rng: np.random.Generator, pieces: _Pieces) -> None:
    """Blocks of buildings with gaps (doorways, alleys) along both sides, to the scene's edge."""
    H, cross_x, cross_half = f.H, f.cross_x, f.cross_half
    for side, front in ((1, f.north_front), (-1, f.south_front)):
        x = -H - 5.0
        while x < H + 5.0:
            length = float(rng.uniform(6.0, 25.0))
            x_end = min(x + length, H + 5.0)
            if side == 1 and cross_x is not None:
                # the side street cuts the northern row
                if x < cross_x + cross_half and x_end > cross_x - cross_half:
                    if x < cross_x - cross_half:
                        x_end = cross_x - cross_half
                    else:
                        x = cross_x + cross_half
                        continue
            jitter = float(rng.uniform(-0.6, 0.6))
            y_face = front + side * max(jitter, -0.6)
            far = side * (H + 5.0)
            if x_end - x > 1.0:
                pieces.add(_ccw(_rect(x, min(y_face, far), x_end, max(y_face, far))), "building")
            gap = float(rng.uniform(1.6, 4.0))
            # a doorway/alley: pedestrians appear from and vanish into it
            pieces.doorways.append((x_end + gap / 2, front + side * 1.5))
            x = x_end + gap


def _parked_cars(f: _Frame, scene: SceneRecipe, rng: np.random.Generator, pieces: _Pieces, ego_length: float,
                 ego_width: float, ego_parked: bool) -> None:
    """Cars in the central parking lane, clear of the parked ego and of the side street's junction."""
    H, cross_x, cross_half, carriage = f.H, f.cross_x, f.cross_half, f.carriage
    keep_out = [box(-ego_length / 2 - 1.0, -ego_width / 2 - 0.6, ego_length / 2 + 1.0, ego_width / 2 + 0.6)] if ego_parked else []
    if cross_x is not None:
        keep_out.append(box(cross_x - cross_half - 6.0, -carriage, cross_x + cross_half + 6.0, carriage))
    keep_out_geom = prep(shapely.union_all(keep_out)) if keep_out else None
    fill = min(0.9, 0.55 * scene.structure_density)
    x = -H
    while x < H:
        slot = float(rng.uniform(5.2, 6.5))
        car_len = float(rng.uniform(3.9, 4.9))
        car_w = float(rng.uniform(1.7, 1.9))
        if rng.random() < fill:
            cx = x + slot / 2
            cy = detrandom.normal(rng, 0.0, 0.08)
            yaw = float(rng.choice([0.0, np.pi]) + detrandom.normal(rng, 0.0, 0.03))
            poly = _ccw(box_corners(cx, cy, car_w, car_len, yaw))
            if keep_out_geom is None or not keep_out_geom.intersects(Polygon(poly)):
                pieces.add(poly, "parked_car")
        x += slot


def _fits(pieces: _Pieces, forbidden, poly: np.ndarray, clearance: float) -> bool:
    """Whether ``poly`` stays out of ``forbidden`` and ``clearance`` metres from every piece."""
    geom = Polygon(poly)
    if forbidden.intersects(geom):
        return False
    return not any(geom.distance(Polygon(other)) < clearance for other in pieces.polygons)


def _forbidden(f: _Frame):
    """The driving lanes, the parking lane and the side street: no sidewalk object goes there."""
    parts = [box(-f.H - 10, -f.carriage, f.H + 10, f.carriage)]
    if f.cross_x is not None:
        parts.append(box(f.cross_x - f.cross_half, 0.0, f.cross_x + f.cross_half, f.H + 10))
    return prep(shapely.union_all(parts))


def _curb_cars(f: _Frame, scene: SceneRecipe, rng: np.random.Generator, pieces: _Pieces) -> None:
    """Cars parked along both curbs, on the sidewalk side, ``scene.curb_parking`` of the slots filled."""
    forbidden = _forbidden(f)
    for side in (1, -1):
        x = -f.H - 3.0
        while x < f.H + 3.0:
            slot = float(rng.uniform(6.5, 8.5))
            car_len = float(rng.uniform(3.9, 4.9))
            car_w = float(rng.uniform(1.7, 1.9))
            if rng.random() < scene.curb_parking:
                cx = x + slot / 2 + float(rng.uniform(-0.3, 0.3))
                cy = side * (f.carriage + CURB_GAP + car_w / 2 + float(rng.uniform(0.0, 0.15)))
                yaw = float(detrandom.normal(rng, 0.0, 0.02)) + (0.0 if side == -1 else np.pi)
                poly = _ccw(box_corners(cx, cy, car_w, car_len, yaw))
                if _fits(pieces, forbidden, poly, 0.4):
                    pieces.add(poly, "parked_car")
            x += slot


def _kiosks_and_columns(f: _Frame, scene: SceneRecipe, rng: np.random.Generator, pieces: _Pieces) -> None:
    """Kiosks and bus shelters (boxes) and advertising columns (round) on both sidewalks, a
    walkable gap from everything else: ``scene.kiosks`` and ``scene.columns`` of each per side (mean)."""
    forbidden = _forbidden(f)
    for side, front in ((1, f.north_front), (-1, f.south_front)):
        lo, hi = f.carriage + 1.0, abs(front) - 2.0
        if hi <= lo:
            continue
        for _ in range(detrandom.poisson(rng, scene.kiosks)):
            for _attempt in range(10):
                length, depth = float(rng.uniform(2.0, 4.0)), float(rng.uniform(1.2, 2.4))
                kx, ky = float(rng.uniform(-f.H, f.H)), side * float(rng.uniform(lo + depth / 2, max(lo + depth / 2, hi - depth / 2)))
                poly = box_corners(kx, ky, depth, length, float(detrandom.normal(rng, 0.0, 0.05)))
                if _fits(pieces, forbidden, poly, 1.6):
                    pieces.add(_ccw(poly), "kiosk")
                    break
        for _ in range(detrandom.poisson(rng, scene.columns)):
            for _attempt in range(10):
                radius = float(rng.uniform(0.45, 0.7))
                cx, cy = float(rng.uniform(-f.H, f.H)), side * float(rng.uniform(lo + radius, max(lo + radius, hi - radius)))
                poly = regular_polygon(cx, cy, radius, 12, float(rng.uniform(0, np.pi)))
                if _fits(pieces, forbidden, poly, 1.6):
                    pieces.add(_ccw(poly), "column")
                    break


def _street_furniture(f: _Frame, scene: SceneRecipe, rng: np.random.Generator, pieces: _Pieces) -> None:
    """Poles by the curb, a row of trees, low walls, planters and kiosks on both sidewalks, each
    kept clear of the lanes and a walkable gap from everything already placed."""
    H, cross_x, cross_half, carriage = f.H, f.cross_x, f.cross_half, f.carriage
    lanes = box(-H - 10, -carriage, H + 10, carriage)
    forbidden = [lanes]
    if cross_x is not None:
        forbidden.append(box(cross_x - cross_half, 0.0, cross_x + cross_half, H + 10))
    forbidden_geom = prep(shapely.union_all(forbidden))
    placed = [Polygon(p) for p in pieces.polygons]

    def try_place(poly: np.ndarray, kind: str, clearance: float = SIDEWALK_CLEARANCE) -> bool:
        geom = Polygon(poly)
        if forbidden_geom.intersects(geom):
            return False
        if any(geom.distance(other) < clearance for other in placed):
            return False
        placed.append(geom)
        pieces.add(_ccw(poly), kind)
        return True

    density = scene.structure_density
    for side, front in ((1, f.north_front), (-1, f.south_front)):
        for _ in range(detrandom.poisson(rng, density * 2 * H / 9.0)):  # poles by the curb
            px = float(rng.uniform(-H, H))
            py = side * (carriage + float(rng.uniform(0.4, 0.7)))
            half = float(rng.uniform(0.06, 0.12))
            try_place(_rect(px - half, py - half, px + half, py + half), "pole", clearance=1.5)
        for _ in range(detrandom.poisson(rng, density * 2 * H / 12.0)):  # trees in a row
            tx = float(rng.uniform(-H, H))
            ty = side * (carriage + float(rng.uniform(1.2, 2.0)))
            try_place(regular_polygon(tx, ty, float(rng.uniform(0.15, 0.3)), 8, float(rng.uniform(0, np.pi))), "tree", clearance=2.0)
        for _ in range(detrandom.poisson(rng, density * 3.0)):  # low walls, planters, kiosks
            length = float(rng.uniform(2.0, 6.0))
            thick = float(rng.uniform(0.2, 0.35)) if rng.random() < 0.8 else float(rng.uniform(1.0, 2.0))
            lo, hi = carriage + 2.0, abs(front) - 1.5
            if hi <= lo:
                continue
            wx = float(rng.uniform(-H, H))
            wy = side * float(rng.uniform(lo, hi))
            yaw = float(rng.choice([0.0, np.pi / 2]) + detrandom.normal(rng, 0.0, 0.1))
            try_place(box_corners(wx, wy, thick, length, yaw), "wall", clearance=1.6)


def generate_layout(scene: SceneRecipe, rng: np.random.Generator, ego_length: float, ego_width: float, ego_parked: bool) -> StaticWorld:
    """Draw a shared-space street from ``scene``; deterministic given ``rng``'s state.

    The steps draw from ``rng`` in this order (the order is part of every data set's fingerprint):
    the street's frame, the building fronts, the parked cars, the cars along the curbs (only when
    ``curb_parking > 0``), the kiosks and columns (only when either is asked for), the street furniture.
    """
    f = _street_frame(scene, rng, ego_length)
    pieces = _Pieces()
    _building_fronts(f, rng, pieces)
    _parked_cars(f, scene, rng, pieces, ego_length, ego_width, ego_parked)
    if scene.curb_parking > 0:
        _curb_cars(f, scene, rng, pieces)
    if scene.kiosks > 0 or scene.columns > 0:
        _kiosks_and_columns(f, scene, rng, pieces)
    _street_furniture(f, scene, rng, pieces)
    street = StreetGeometry(
        half_size=f.H,
        lane_width=f.lane_width,
        eastbound_y=-(PARKING_HALF_WIDTH + f.lane_width / 2),
        westbound_y=PARKING_HALF_WIDTH + f.lane_width / 2,
        north_front=f.north_front,
        south_front=f.south_front,
        cross_x=f.cross_x,
        doorways=tuple(pieces.doorways),
    )
    return StaticWorld(street=street, polygons=pieces.polygons, kinds=pieces.kinds)
