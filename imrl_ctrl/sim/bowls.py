"""Parametric bowl geometry: one set of parameters, two consistent descriptions of the solid.

From a :class:`~imrl_ctrl.config.BowlConfig`, :func:`make_bowl` builds

1. a closed, consistently oriented triangle mesh of the bowl *solid* (for FCL collision checks in the
   safety layer), and
2. a set of boxes whose union is the same solid (for MuJoCo, which collides a mesh as its convex hull
   and so cannot represent a concave bowl with one mesh geom).

Frame (metres): origin at the centre of the bowl's outer bottom face (the face standing on the
table), z up. With ``t = wall_thickness_m``, ``d = depth_m`` and ``h = t + d`` (the rim):

* bottom slab: z in [0, t], horizontally the *outer* boundary;
* wall: z in [0, h], between the inner boundary and the outer boundary;
* cavity (empty, where the food goes): z in (t, h), strictly inside the inner boundary.

Boundaries. Both are regular polygons with ``K`` sides sharing the edge normals
``n_j = (cos 2 pi j / K, sin 2 pi j / K)``, ``j = 0 .. K-1``:

* square bowls: ``K = 4``; the inner boundary is the square of half side ``r = inner_diameter_m / 2``;
* circular bowls: ``K = segments``; the inner boundary is the regular K-gon *circumscribed* about the
  inner circle of radius ``r``: its edges are tangent to the circle (apothem ``r``), its vertices lie at
  radius ``r / cos(pi / K)``. The cavity therefore contains the ideal cylinder and is larger than it by
  the factor ``K tan(pi / K) / pi`` (1.0032 for K = 32).

In both cases the outer boundary is the same polygon with apothem ``r + t``, so the wall is exactly
``t`` thick everywhere, measured perpendicular to each flat face.

Box decomposition (exact, not an approximation). Wall box ``j`` spans the full height, radially
``[r, r + t]`` along ``n_j`` and tangentially ``|u| <= (r + t) tan(pi / K)``: its four vertical outer
edges are the outer polygon's vertices, and it overlaps its neighbours only inside the wall (near the
inner corners), so the union of the wall boxes *is* the polygonal annulus: no gap at any joint. The
floor (z in [0, t] inside the inner polygon) is one box for a square bowl; for a K-gon it is the largest
axis-aligned square inscribed in the inner polygon plus, for each edge, a strip box from the edge
inwards to that square, each contained in the polygon and together covering it (a point on the floor
lies in at most a few floor boxes, which keeps MuJoCo's contact count low). The mesh and the boxes
describe the same solid up to floating-point rounding (~1e-15 m); ``tests/unit/test_bowls.py``
checks the agreement to 1e-6 m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import BowlConfig

if TYPE_CHECKING:
    import mujoco

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int32]
BoolArray = NDArray[np.bool_]

MIN_SEGMENTS = 8
"""Fewest polygon sides accepted for a circular bowl."""

_EPS_M = 1e-12  # geometric comparisons inside the generator [m]


def _frozen(a: object, shape: tuple[int, ...]) -> FloatArray:
    arr: FloatArray = np.array(a, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"expected shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


def _as_points(points: object, dim: int, what: str) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == dim:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != dim:
        raise ValueError(f"{what} must have shape (N, {dim}), got {p.shape}")
    return p


def _quat_z(angle_rad: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation by ``angle_rad`` about +z."""
    return (math.cos(angle_rad / 2.0), 0.0, 0.0, math.sin(angle_rad / 2.0))


def _rotation_matrix(quat_wxyz: FloatArray) -> FloatArray:
    w, x, y, z = quat_wxyz / np.linalg.norm(quat_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True, eq=False)
class BoxPiece:
    """One box of the bowl's decomposition, in the bowl frame.

    Attributes:
        center_m: (3,) float64, box centre [m].
        half_size_m: (3,) float64, half extents along the box's own x, y, z axes [m] (MuJoCo box ``size``).
        quat_wxyz: (4,) float64, unit quaternion (w, x, y, z) rotating box axes into the bowl frame.
        role: ``"floor"`` (z in [0, t], inside the inner boundary) or ``"wall"`` (full height, between
            the inner and the outer boundary). Wall box j's local +x is the outward edge normal n_j.

    Arrays are read-only. Compared by identity (``eq=False``): arrays have no scalar ``==``.
    """

    center_m: FloatArray
    half_size_m: FloatArray
    quat_wxyz: FloatArray
    role: Literal["floor", "wall"] = "wall"

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", _frozen(self.center_m, (3,)))
        object.__setattr__(self, "half_size_m", _frozen(self.half_size_m, (3,)))
        q = np.asarray(self.quat_wxyz, dtype=np.float64)
        object.__setattr__(self, "quat_wxyz", _frozen(q / np.linalg.norm(q), (4,)))
        if np.any(self.half_size_m <= 0):
            raise ValueError(f"box half sizes must be > 0, got {self.half_size_m}")

    @property
    def rotation(self) -> FloatArray:
        """(3, 3) rotation matrix; columns are the box axes in the bowl frame."""
        return _rotation_matrix(self.quat_wxyz)

    @property
    def volume_m3(self) -> float:
        """Box volume [m^3]."""
        return float(8.0 * np.prod(self.half_size_m))

    def local(self, points_m: object) -> FloatArray:
        """Points (N, 3) in the bowl frame [m] -> (N, 3) in the box frame [m]."""
        p = _as_points(points_m, 3, "points_m")
        return np.asarray((p - self.center_m) @ self.rotation)

    def contains(self, points_m: object, *, tol_m: float = 0.0) -> BoolArray:
        """(N,) bool: point (N, 3) [m] lies in the box grown by ``tol_m`` on every side."""
        q = self.local(points_m)
        return np.asarray(np.all(np.abs(q) <= self.half_size_m + tol_m, axis=1))

    def distance(self, points_m: object) -> FloatArray:
        """(N,) Euclidean distance [m] from each point (N, 3) [m] to the box (0 inside)."""
        q = self.local(points_m)
        return np.asarray(np.linalg.norm(np.maximum(np.abs(q) - self.half_size_m, 0.0), axis=1))


@dataclass(frozen=True, eq=False)
class BowlGeometry:
    """The bowl solid as a mesh and as boxes, both in the bowl frame (see the module docstring).

    Attributes:
        config: the bowl parameters this was made from.
        vertices_m: (V, 3) float64 mesh vertices [m].
        triangles: (F, 3) int32 vertex indices; counter-clockwise seen from outside the solid (outward
            normals). Closed 2-manifold: every edge is shared by exactly two triangles.
        pieces: boxes whose union is the same solid (floor boxes first, then wall box j = 0 .. K-1).
        rim_height_m: z of the rim top, ``wall_thickness_m + depth_m`` [m].
        inner_bottom_z_m: z of the cavity floor, ``wall_thickness_m`` [m].
        sides: K, number of sides of the boundary polygons (4 for square, ``segments`` for circular).

    Arrays are read-only. Compared by identity (``eq=False``).
    """

    config: BowlConfig
    vertices_m: FloatArray
    triangles: IntArray
    pieces: tuple[BoxPiece, ...]
    rim_height_m: float
    inner_bottom_z_m: float
    sides: int

    def __post_init__(self) -> None:
        v = np.array(self.vertices_m, dtype=np.float64)
        f = np.array(self.triangles, dtype=np.int32)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"vertices must be (V, 3) and triangles (F, 3), got {v.shape} and {f.shape}")
        v.setflags(write=False)
        f.setflags(write=False)
        object.__setattr__(self, "vertices_m", v)
        object.__setattr__(self, "triangles", f)
        object.__setattr__(self, "pieces", tuple(self.pieces))

    # --- boundary polygons -------------------------------------------------------------------------

    @property
    def inner_apothem_m(self) -> float:
        """Distance from the axis to each flat inner wall face, ``inner_diameter_m / 2`` [m]."""
        return self.config.inner_radius_m

    @property
    def outer_apothem_m(self) -> float:
        """Distance from the axis to each flat outer wall face, inner apothem + wall thickness [m]."""
        return self.config.inner_radius_m + self.config.wall_thickness_m

    @property
    def edge_normals(self) -> FloatArray:
        """(K, 2) outward unit normals of the polygon edges, n_j at angle 2 pi j / K."""
        return _edge_normals(self.sides)

    def polygon_vertices_xy(self, apothem_m: float) -> FloatArray:
        """(K, 2) vertices [m] of the boundary polygon with the given apothem; vertex j joins edges j, j+1."""
        return _polygon_vertices(self.sides, apothem_m)

    # --- cavity queries ----------------------------------------------------------------------------

    def inner_boundary_distance(self, points_xy: object) -> FloatArray:
        """Signed horizontal distance [m] from points (N, 2) [m] to the inner wall, positive inside.

        Exact Euclidean distance to the inner boundary polygon in the xy plane, in both directions
        (outside, near a corner, the distance to that corner). The heights are not looked at.
        """
        p = _as_points(points_xy, 2, "points_xy")
        r = self.inner_apothem_m
        n = self.edge_normals
        slack = r - p @ n.T  # (N, K): distance inside each edge line
        inside_d = slack.min(axis=1)
        out = inside_d.copy()
        outside = inside_d < 0.0
        if np.any(outside):
            a = self.polygon_vertices_xy(r)  # vertex j ends edge j (from vertex j-1 to vertex j)
            start = np.roll(a, 1, axis=0)
            seg = a - start  # (K, 2)
            q = p[outside][:, None, :] - start[None, :, :]  # (M, K, 2)
            s = np.clip(np.einsum("mkd,kd->mk", q, seg) / np.einsum("kd,kd->k", seg, seg), 0.0, 1.0)
            dist = np.linalg.norm(q - s[..., None] * seg[None, :, :], axis=2).min(axis=1)
            out[outside] = -dist
        return np.asarray(out)

    def inside_inner_xy(self, points_xy: object) -> BoolArray:
        """Whether points (N, 2) [m] lie inside (or on) the inner wall in the xy plane: the sign of
        ``inner_boundary_distance`` without computing the distance outside (much cheaper)."""
        p = _as_points(points_xy, 2, "points_xy")
        return np.asarray((self.inner_apothem_m - p @ self.edge_normals.T).min(axis=1) >= 0.0)

    def inside_cavity(self, points_m: object) -> BoolArray:
        """(N,) bool: points (N, 3) [m] strictly inside the empty food cavity.

        Strictly above the cavity floor (z > t), strictly below the rim (z < t + depth) and strictly
        within the inner boundary polygon.
        """
        p = _as_points(points_m, 3, "points_m")
        z = p[:, 2]
        in_height = (z > self.inner_bottom_z_m) & (z < self.rim_height_m)
        return np.asarray(in_height & (self.inner_boundary_distance(p[:, :2]) > 0.0))

    # --- volumes -----------------------------------------------------------------------------------

    @property
    def volume_m3(self) -> float:
        """Volume of the cavity up to the rim [m^3]: the K-gon (or square) prism, not the ideal cylinder."""
        return _polygon_area(self.sides, self.inner_apothem_m) * self.config.depth_m

    @property
    def solid_volume_m3(self) -> float:
        """Volume of the bowl material [m^3], from the mesh by the divergence theorem."""
        v = self.vertices_m[self.triangles]  # (F, 3, 3)
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)

    @property
    def analytic_solid_volume_m3(self) -> float:
        """Volume of the bowl material [m^3] from the parameters (outer prism minus cavity)."""
        return _polygon_area(self.sides, self.outer_apothem_m) * self.rim_height_m - self.volume_m3


def _box(
    center: Sequence[float], half: Sequence[float], quat: Sequence[float], role: Literal["floor", "wall"]
) -> BoxPiece:
    return BoxPiece(np.array(center, dtype=np.float64), np.array(half, dtype=np.float64), np.array(quat), role)


def _edge_normals(k: int) -> FloatArray:
    ang = 2.0 * np.pi * np.arange(k) / k
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


def _polygon_vertices(k: int, apothem_m: float) -> FloatArray:
    ang = (2.0 * np.arange(k) + 1.0) * np.pi / k
    rad = apothem_m / math.cos(math.pi / k)
    return np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)


def _polygon_area(k: int, apothem_m: float) -> float:
    return k * apothem_m**2 * math.tan(math.pi / k)


def _mesh(k: int, r_in: float, r_out: float, t: float, h: float) -> tuple[FloatArray, IntArray]:
    """Closed mesh of the bowl solid: (4K + 2, 3) vertices, (8K, 3) outward-CCW triangles."""
    outer = _polygon_vertices(k, r_out)
    inner = _polygon_vertices(k, r_in)

    def ring(xy: FloatArray, z: float) -> FloatArray:
        return np.column_stack([xy, np.full(k, z)])

    verts = np.vstack(
        [
            ring(outer, 0.0),  # A: 0 .. K-1, outer bottom edge
            ring(outer, h),  # B: K .. 2K-1, outer rim edge
            ring(inner, h),  # C: 2K .. 3K-1, inner rim edge
            ring(inner, t),  # D: 3K .. 4K-1, cavity floor edge
            [[0.0, 0.0, 0.0], [0.0, 0.0, t]],  # c0 = 4K (outer bottom centre), c1 = 4K+1 (floor centre)
        ]
    )
    i = np.arange(k)
    j = (i + 1) % k
    a0, a1, b0, b1 = i, j, k + i, k + j
    c0_, c1_, d0, d1 = 2 * k + i, 2 * k + j, 3 * k + i, 3 * k + j
    cb = np.full(k, 4 * k)
    cf = np.full(k, 4 * k + 1)
    tris = np.vstack(
        [
            np.column_stack([cb, a1, a0]),  # outer bottom face, normal -z
            np.column_stack([a0, a1, b1]),  # outer wall, normal +n
            np.column_stack([a0, b1, b0]),
            np.column_stack([b0, b1, c1_]),  # rim top, normal +z
            np.column_stack([b0, c1_, c0_]),
            np.column_stack([d0, c1_, d1]),  # inner wall, normal -n (into the cavity)
            np.column_stack([d0, c0_, c1_]),
            np.column_stack([cf, d0, d1]),  # cavity floor, normal +z
        ]
    ).astype(np.int32)
    return verts, tris


def _floor_pieces_polygon(k: int, r: float, t: float) -> list[BoxPiece]:
    """Boxes whose union is the K-gon (apothem r) prism z in [0, t]: inscribed square + one strip per edge."""
    normals = _edge_normals(k)
    verts = _polygon_vertices(k, r)
    a = float(np.min(r / (np.abs(normals[:, 0]) + np.abs(normals[:, 1]))))  # largest inscribed square
    corners = np.array([[a, a], [-a, a], [-a, -a], [a, -a]])
    half_t = r * math.tan(math.pi / k)  # half edge length
    pieces = [_box((0.0, 0.0, t / 2.0), (a, a, t / 2.0), (1.0, 0.0, 0.0, 0.0), "floor")]
    for e in range(k):
        n = normals[e]
        v_lo, v_hi = verts[e - 1], verts[e]  # ends of edge e
        # Lowest n-coordinate over the part of wedge (0, v_lo, v_hi) outside the square: attained at a
        # wedge corner, where a wedge ray leaves the square, or at a square corner inside the wedge.
        cand = [v_lo, v_hi]
        for v in (v_lo, v_hi):
            cand.append(v * (a / np.max(np.abs(v))))
        for c in corners:
            # inside the closed wedge: on the inner side of both rays and of the edge
            if _cross2(v_lo, c) >= -_EPS_M and _cross2(c, v_hi) >= -_EPS_M and c @ n <= r + _EPS_M:
                cand.append(c)
        depth = r - min(float(c @ n) for c in cand)
        if depth <= _EPS_M:
            continue
        ang = 2.0 * math.pi * e / k
        s_mid = r - depth / 2.0
        pieces.append(
            _box((s_mid * n[0], s_mid * n[1], t / 2.0), (depth / 2.0, half_t, t / 2.0), _quat_z(ang), "floor")
        )
    return pieces


def _cross2(u: FloatArray, v: FloatArray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _wall_pieces_polygon(k: int, r_in: float, r_out: float, h: float) -> list[BoxPiece]:
    """Box j: radially [r_in, r_out] along n_j, tangentially |u| <= r_out tan(pi/K), z in [0, h]."""
    half_u = r_out * math.tan(math.pi / k)
    half_s = (r_out - r_in) / 2.0
    s_mid = (r_in + r_out) / 2.0
    pieces = []
    for j, n in enumerate(_edge_normals(k)):
        ang = 2.0 * math.pi * j / k
        pieces.append(_box((s_mid * n[0], s_mid * n[1], h / 2.0), (half_s, half_u, h / 2.0), _quat_z(ang), "wall"))
    return pieces


def _pieces_square(r: float, t: float, h: float) -> list[BoxPiece]:
    """Square bowl: one floor box and four axis-aligned walls (the +-x walls carry the corners)."""
    ident = (1.0, 0.0, 0.0, 0.0)
    c = r + t / 2.0
    return [
        _box((0.0, 0.0, t / 2.0), (r, r, t / 2.0), ident, "floor"),
        _box((c, 0.0, h / 2.0), (t / 2.0, r + t, h / 2.0), ident, "wall"),
        _box((0.0, c, h / 2.0), (r, t / 2.0, h / 2.0), ident, "wall"),
        _box((-c, 0.0, h / 2.0), (t / 2.0, r + t, h / 2.0), ident, "wall"),
        _box((0.0, -c, h / 2.0), (r, t / 2.0, h / 2.0), ident, "wall"),
    ]


def make_bowl(config: BowlConfig, *, segments: int = 32) -> BowlGeometry:
    """Build the mesh and the MuJoCo boxes of a bowl from its config.

    Args:
        config: bowl parameters (metres).
        segments: sides K of the polygon standing in for a circular bowl's circle (circumscribed about
            it, see the module docstring); ignored for square bowls (K = 4). At least 8.

    Returns:
        The geometry in the bowl frame. For K sides: the mesh has 4K + 2 vertices and 8K triangles;
        the boxes are 4 walls + 1 floor (square), or K walls + 1 + (up to K) floor boxes (circular).

    Raises:
        ValueError: ``segments < 8``.
    """
    if isinstance(segments, bool) or not isinstance(segments, int) or segments < MIN_SEGMENTS:
        raise ValueError(f"segments must be an int >= {MIN_SEGMENTS}, got {segments!r}")
    t = config.wall_thickness_m
    h = t + config.depth_m
    r_in = config.inner_radius_m
    r_out = r_in + t
    k = 4 if config.shape == "square" else segments
    verts, tris = _mesh(k, r_in, r_out, t, h)
    if config.shape == "square":
        pieces = _pieces_square(r_in, t, h)
    else:
        pieces = _floor_pieces_polygon(k, r_in, t) + _wall_pieces_polygon(k, r_in, r_out, h)
        _check_within_outer(pieces, k, r_out, h)
    return BowlGeometry(
        config=config,
        vertices_m=verts,
        triangles=tris,
        pieces=tuple(pieces),
        rim_height_m=h,
        inner_bottom_z_m=t,
        sides=k,
    )


def _check_within_outer(pieces: Sequence[BoxPiece], k: int, r_out: float, h: float) -> None:
    """Invariant: every box corner lies within the outer prism (boxes never stick out of the solid)."""
    normals = _edge_normals(k)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    for p in pieces:
        corners = p.center_m + (signs * p.half_size_m) @ p.rotation.T
        if np.any(corners[:, :2] @ normals.T > r_out + 1e-9) or np.any(corners[:, 2] > h + 1e-9):
            raise RuntimeError(f"internal error: bowl box {p} leaves the outer boundary (K = {k})")


def add_bowl_to_body(
    body: mujoco.MjsBody,
    geometry: BowlGeometry,
    *,
    contype: int,
    conaffinity: int,
    friction: tuple[float, float, float],
    rgba: Sequence[float],
    name_prefix: str = "bowl",
) -> list[str]:
    """Add one MuJoCo box geom per piece to ``body`` (an ``mujoco.MjsBody`` of an ``MjSpec``).

    The geoms are placed in the body's frame, which is taken as the bowl frame (origin at the centre
    of the outer bottom face, z up). Names are ``{name_prefix}_floor_NN`` and ``{name_prefix}_wall_NN``
    (NN counts each role from 00); they must not already exist in the spec.

    Args:
        body: the body to add the geoms to.
        geometry: from :func:`make_bowl`.
        contype, conaffinity: MuJoCo contact bitmasks of every geom.
        friction: (sliding, torsional, rolling) MuJoCo friction.
        rgba: (4,) colour in [0, 1] (typically ``geometry.config.color_rgba``).
        name_prefix: prefix of the geom names.

    Returns:
        The geom names, in the order of ``geometry.pieces``.
    """
    import mujoco

    names: list[str] = []
    count = {"floor": 0, "wall": 0}
    for piece in geometry.pieces:
        name = f"{name_prefix}_{piece.role}_{count[piece.role]:02d}"
        count[piece.role] += 1
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[float(x) for x in piece.half_size_m],
            pos=[float(x) for x in piece.center_m],
            quat=[float(x) for x in piece.quat_wxyz],
            rgba=[float(x) for x in rgba],
            contype=int(contype),
            conaffinity=int(conaffinity),
            friction=[float(x) for x in friction],
        )
        names.append(name)
    return names
