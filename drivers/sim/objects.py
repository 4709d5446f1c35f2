"""Objects for the simulated cell: the 18 named test objects, a generator of training objects that never
yields a test object, and a loader for a user's folder of URDFs.

An ObjectSpec is plain data; `SimWorld.spawn` turns it into a PyBullet body. Sizes are full extents in
metres. Every test object fits a 0.08 m gripper: its narrowest horizontal extent is at most 0.065 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from targo.core.errors import ConfigError, UnknownNameError


@dataclass(frozen=True)
class ObjectSpec:
    """What to build: `shape` is box (size = x, y, z), cylinder (radius, height), prism (sides, circumradius,
    height) or urdf (path, relative to pybullet_data unless absolute, with `scale`)."""

    name: str
    shape: str
    dims: tuple = ()
    urdf: str = ""
    scale: float = 1.0
    mass: float = 0.15
    color: tuple = (0.8, 0.2, 0.2, 1.0)
    tags: tuple = field(default=())

    def signature(self) -> tuple:
        """Shape and sorted dimensions, for telling objects apart regardless of name."""
        if self.shape == "urdf":
            return ("urdf", Path(self.urdf).name, round(self.scale, 3))
        if self.shape == "prism":
            return ("prism", int(self.dims[0]), *sorted(self.dims[1:]))
        return (self.shape, *sorted(self.dims))


# Distinct, saturated colours so a colour-aware segmenter has something to work with, as on a real table.
PALETTE = [
    (0.85, 0.15, 0.15, 1),
    (0.15, 0.55, 0.85, 1),
    (0.95, 0.75, 0.10, 1),
    (0.20, 0.70, 0.30, 1),
    (0.60, 0.25, 0.75, 1),
    (0.95, 0.45, 0.10, 1),
    (0.10, 0.75, 0.70, 1),
    (0.85, 0.30, 0.60, 1),
    (0.45, 0.30, 0.15, 1),
    (0.20, 0.20, 0.60, 1),
    (0.55, 0.75, 0.15, 1),
    (0.70, 0.10, 0.30, 1),
]


def _c(i: int) -> tuple:
    return PALETTE[i % len(PALETTE)]


TEST_OBJECTS: tuple[ObjectSpec, ...] = (
    ObjectSpec("cube", "box", (0.045, 0.045, 0.045), mass=0.12, color=_c(0)),
    ObjectSpec("tea_box", "box", (0.05, 0.08, 0.10), mass=0.15, color=_c(1)),
    ObjectSpec("juice_box", "box", (0.04, 0.065, 0.12), mass=0.2, color=_c(2)),
    ObjectSpec("flat_box", "box", (0.055, 0.10, 0.045), mass=0.12, color=_c(3)),
    ObjectSpec("tall_box", "box", (0.045, 0.045, 0.14), mass=0.15, color=_c(4)),
    ObjectSpec("bar", "box", (0.035, 0.11, 0.05), mass=0.1, color=_c(5)),
    ObjectSpec("can", "cylinder", (0.03, 0.10), mass=0.2, color=_c(6)),
    ObjectSpec("thin_cylinder", "cylinder", (0.02, 0.12), mass=0.1, color=_c(7)),
    ObjectSpec("puck", "cylinder", (0.032, 0.05), mass=0.12, color=_c(8)),
    ObjectSpec("bottle", "cylinder", (0.024, 0.15), mass=0.2, color=_c(9)),
    ObjectSpec("hex_nut", "prism", (6, 0.03, 0.05), mass=0.12, color=_c(10)),
    ObjectSpec("hex_tall", "prism", (6, 0.024, 0.11), mass=0.15, color=_c(11)),
    ObjectSpec("tri_prism", "prism", (3, 0.035, 0.06), mass=0.1, color=_c(0)),
    ObjectSpec("oct_prism", "prism", (8, 0.03, 0.08), mass=0.15, color=_c(1)),
    ObjectSpec("duck", "urdf", urdf="duck_vhacd.urdf", scale=0.75, mass=0.1, color=_c(2)),
    ObjectSpec("lego", "urdf", urdf="lego/lego.urdf", scale=1.6, mass=0.08, color=_c(3)),
    ObjectSpec("small_cube", "urdf", urdf="cube_small.urdf", scale=1.0, mass=0.1, color=_c(4)),
    ObjectSpec("teddy", "urdf", urdf="teddy_vhacd.urdf", scale=0.7, mass=0.1, color=_c(5)),
)


def catalog(objects_dir: str | Path | None = None) -> dict[str, ObjectSpec]:
    """The test catalog by name: the built-in 18, or every *.urdf in a user's folder."""
    if objects_dir is None:
        return {o.name: o for o in TEST_OBJECTS}
    folder = Path(objects_dir)
    if not folder.is_dir():
        raise ConfigError(f"objects folder {str(folder)!r} does not exist")
    urdfs = sorted(folder.glob("*.urdf"))
    if not urdfs:
        raise ConfigError(f"objects folder {str(folder)!r} holds no .urdf files")
    return {u.stem: ObjectSpec(u.stem, "urdf", urdf=str(u.resolve()), color=_c(i)) for i, u in enumerate(urdfs)}


def pick(names: list[str], objects: dict[str, ObjectSpec]) -> list[ObjectSpec]:
    out = []
    for n in names:
        if n not in objects:
            raise UnknownNameError("object", n, list(objects))
        out.append(objects[n])
    return out


def _close(a: tuple, b: tuple, tol: float) -> bool:
    if a[0] != b[0] or len(a) != len(b):
        return False
    if a[0] == "urdf":
        return a[1] == b[1] and abs(a[2] - b[2]) <= tol * b[2]
    if a[0] == "prism" and a[1] != b[1]:
        return False
    nums = [(x, y) for x, y in zip(a[1:], b[1:]) if isinstance(x, float)]
    return all(abs(x - y) <= tol * y for x, y in nums)


def is_test_object(spec: ObjectSpec, tol: float = 0.15) -> bool:
    """True if `spec` is (within `tol` relative size) one of the test objects."""
    sig = spec.signature()
    return any(_close(sig, t.signature(), tol) for t in TEST_OBJECTS)


def training_objects(rng: np.random.Generator, n: int) -> list[ObjectSpec]:
    """`n` random graspable primitives for training scenes; anything resembling a test object is redrawn."""
    out: list[ObjectSpec] = []
    while len(out) < n:
        kind = rng.choice(["box", "cylinder", "prism"], p=[0.45, 0.3, 0.25])
        i = len(out)
        color = tuple(float(c) for c in rng.uniform(0.1, 0.95, 3)) + (1.0,)
        dims: tuple[float, ...]
        if kind == "box":
            narrow = rng.uniform(0.025, 0.065)
            dims = (
                round(float(narrow), 4),
                round(float(rng.uniform(narrow, 0.11)), 4),
                round(float(rng.uniform(0.035, 0.15)), 4),
            )
            spec = ObjectSpec(f"train_box_{i}", "box", dims, mass=0.15, color=color)
        elif kind == "cylinder":
            dims = (round(float(rng.uniform(0.015, 0.032)), 4), round(float(rng.uniform(0.035, 0.15)), 4))
            spec = ObjectSpec(f"train_cylinder_{i}", "cylinder", dims, mass=0.15, color=color)
        else:
            sides = int(rng.choice([3, 5, 6, 7, 8]))
            r_max = 0.035 if sides == 3 else 0.032
            dims = (sides, round(float(rng.uniform(0.018, r_max)), 4), round(float(rng.uniform(0.035, 0.13)), 4))
            spec = ObjectSpec(f"train_prism{sides}_{i}", "prism", dims, mass=0.15, color=color)
        if not is_test_object(spec):
            out.append(spec)
    return out


def prism_mesh(sides: int, radius: float, height: float):
    """Vertices, triangle indices and normals of an upright regular prism centred at the origin, one vertex
    set per face so each face is lit flat."""
    angles = [2 * math.pi * k / sides for k in range(sides)]
    ring = [(radius * math.cos(a), radius * math.sin(a)) for a in angles]
    h = height / 2
    verts: list[tuple[float, float, float]] = []
    normals: list[tuple[float, float, float]] = []
    idx: list[int] = []

    def face(points, normal):
        base = len(verts)
        verts.extend(points)
        normals.extend([normal] * len(points))
        for k in range(1, len(points) - 1):
            idx.extend([base, base + k, base + k + 1])

    face([(x, y, h) for x, y in ring], (0, 0, 1))
    face([(x, y, -h) for x, y in reversed(ring)], (0, 0, -1))
    for k in range(sides):
        (x0, y0), (x1, y1) = ring[k], ring[(k + 1) % sides]
        mid = (angles[k] + angles[(k + 1) % sides] + (2 * math.pi if k == sides - 1 else 0)) / 2
        n = (math.cos(mid), math.sin(mid), 0.0)
        face([(x0, y0, -h), (x1, y1, -h), (x1, y1, h), (x0, y0, h)], n)
    return verts, idx, normals


def contains(spec: ObjectSpec, points_obj: np.ndarray) -> np.ndarray:
    """Which points (object frame, metres, (N, 3)) lie inside the primitive: the exact solid for box, cylinder
    and prism, for GIGA's occupancy labels. URDF bodies have no analytic solid (ValueError)."""
    p = np.asarray(points_obj, float)
    if spec.shape == "box":
        return np.all(np.abs(p) <= np.asarray(spec.dims, float) / 2, axis=1)
    if spec.shape == "cylinder":
        r, h = spec.dims
        return (np.hypot(p[:, 0], p[:, 1]) <= r) & (np.abs(p[:, 2]) <= h / 2)
    if spec.shape == "prism":
        sides, radius, height = int(spec.dims[0]), float(spec.dims[1]), float(spec.dims[2])
        # the faces' outward normals point at the middle of each edge, at the apothem r cos(pi / n)
        mids = 2 * np.pi * (np.arange(sides) + 0.5) / sides
        normals = np.stack([np.cos(mids), np.sin(mids)], axis=1)
        inside = np.all(p[:, :2] @ normals.T <= radius * np.cos(np.pi / sides), axis=1)
        return inside & (np.abs(p[:, 2]) <= height / 2)
    raise ValueError(f"no analytic solid for a {spec.shape} object ({spec.name})")
