"""Clearance of the robot (arm links and spoon) to the bowl and the table, with python-fcl.

This is the only module of the project that calls ``fcl``. Frames: the UR base frame (the model's
world frame); the caller passes the bowl mesh already placed in it (``vertices + bowl_origin``).

Shapes. The robot's collision shapes are its MJCF geoms (capsule, cylinder, box, sphere), posed by
``Kinematics.forward``. The bowl is one static ``fcl.BVHModel`` built from the closed, outward-oriented
triangle mesh of the bowl *solid* (``imrl_ctrl.sim.bowls``). The table is the half space
``z <= table_height_m``: a geom *below* the table top counts as colliding.

Fast check (:meth:`CollisionModel.check`). A geom is clear of an obstacle when its distance is at
least its margin ``M`` (``spoon_margin_m`` or ``arm_margin_m``, plus ``extra_margin_m``). Instead of
``fcl.distance`` (~60 us a pair) every shape is inflated and tested with ``fcl.collide`` (~5 us):

* inflated ("outer") shapes are built once, at margin levels ``M_base + k * LEVEL_STEP_M``,
  ``k = 0 .. ceil(max_extra_margin_m / LEVEL_STEP_M)``; a call uses the level just above ``M`` (outer)
  and the one just below (inner);
* outer shapes *contain* the geom grown by the level's margin: capsule and sphere radius + M (exact),
  box half sizes + M (conservative at edges and corners, by up to (sqrt 3 - 1) M), cylinder radius + M
  and half length + M (conservative at the rim edges, by up to (sqrt 2 - 1) M);
* inner shapes are *contained* in the grown geom: capsule/sphere radius + M, box half sizes + M / sqrt 3,
  cylinder radius and half length + M / sqrt 2;
* outer clear -> the pair is clear; inner colliding -> in collision; otherwise (the geom is within the
  rounding of the level or the corner slack) one exact ``fcl.distance`` decides, against the exact ``M``.

So ``check`` is exact up to fcl's own tolerance (no false alarm from the quantisation or the box corners),
and the levels only make it fast. ``extra_margin_m`` above ``max_extra_margin_m`` raises ValueError.

Inside the solid. The BVH is a triangle *surface*: a thin spoon plate lying wholly inside the 6 mm bowl
wall touches no triangle. So a geom near the bowl that touches no triangle is also tested for its centre
being inside the solid (ray parity against the mesh); inside counts as colliding (clearance 0). ``check``
skips the test for a geom rigidly joined (overlapping level-0 outer shapes, found at construction) to one
that is far from the bowl: a connected union that touches no triangle is wholly inside or wholly outside.
A point whose rays along +z and +x both graze a triangle edge (measure zero) counts as inside.

Table. Tested in closed form, not with ``fcl.Halfspace``: a geom's lowest point is its centre minus its
support along -z (exact for the grown shape, since support functions add under Minkowski sums), and
python-fcl 0.7 crashes the interpreter (segmentation fault) on ``fcl.distance`` with a Halfspace.

Prefilter. Only geoms whose (outer, inflated) bounding sphere reaches the bowl mesh's axis-aligned
bounding box go to fcl.

Motion bound. ``lipschitz_m_per_rad[i]`` bounds how far any point of any outer shape (largest level)
moves per radian of joint i, for every configuration: along the kinematic chain,
``|w_i x (p - a_i)| <= |perp_i(a_{i+1} - a_i)| + sum_k |a_{k+1} - a_k| + |c_g - a_L| + R_g`` (anchors
``a`` of joints i .. L, the last joint before the geom, geom centre ``c_g`` and bounding radius ``R_g``,
all fixed in their bodies). :meth:`CollisionModel.sweep_bound_m` sums it over the joints.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import fcl
import mujoco
import numpy as np
from numpy.typing import NDArray

from safety.kinematics import Kinematics

FloatArray = NDArray[np.float64]

#: spacing of the prebuilt margin levels [m]; extra margins are rounded to the levels either side
LEVEL_STEP_M = 0.0005
#: default largest ``extra_margin_m`` that ``check`` accepts [m]
MAX_EXTRA_MARGIN_M = 0.02
#: the arm's link geoms in the robot MJCF (every link geom except ``base_geom``, fixed on the table)
ARM_GEOMS = (
    "shoulder_geom",
    "shoulder_housing_geom",
    "upper_arm_geom",
    "elbow_geom",
    "forearm_geom",
    "wrist_1_geom",
    "wrist_2_geom",
    "wrist_3_geom",
)
SPOON_BODIES = ("spoon", "spoon_dish")

_CAPSULE, _BOX, _CYLINDER, _SPHERE = (
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER),
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
)
_TYPE_NAMES = {_CAPSULE: "capsule", _BOX: "box", _CYLINDER: "cylinder", _SPHERE: "sphere"}
_PARITY_EPS = 1e-9  # barycentric tolerance below which a ray is taken to graze a triangle edge
_LEVEL_EPS_M = 1e-12  # an extra margin this close to a level counts as on it


@dataclass(frozen=True)
class Clearances:
    """Exact distances [m] from ``fcl.distance`` (table: closed form); 0.0 when in contact or inside.

    Attributes:
        spoon_bowl_m, spoon_table_m: smallest over the spoon geoms.
        arm_bowl_m, arm_table_m: smallest over the arm geoms.
        closest: the pair with the smallest clearance minus its margin, e.g. ``"spoon_handle-bowl"``.
    """

    spoon_bowl_m: float
    spoon_table_m: float
    arm_bowl_m: float
    arm_table_m: float
    closest: str


def _nonneg(x: float, name: str) -> float:
    v = float(x)
    if not math.isfinite(v) or v < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0 [m], got {x!r}")
    return v


class _RayParity:
    """Point-in-solid test of a closed triangle mesh: parity of the crossings of a ray along +axis."""

    def __init__(self, v: FloatArray, tri: NDArray[np.int64], axis: int) -> None:
        u, w = [k for k in range(3) if k != axis]
        p0, p1, p2 = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
        e1, e2 = p1 - p0, p2 - p0
        det = e1[:, u] * e2[:, w] - e1[:, w] * e2[:, u]
        scale = np.maximum(np.abs(e1[:, [u, w]]).max(axis=1), np.abs(e2[:, [u, w]]).max(axis=1))
        keep = np.abs(det) > 1e-12 * np.maximum(scale, 1e-300) ** 2  # triangles parallel to the ray never count
        p0, e1, e2, det = p0[keep], e1[keep], e2[keep], det[keep]
        # barycentric (l1, l2) of a point's (u, w) and the triangle's height along the axis there, each
        # an affine function c_u * pu + c_w * pw + c_1 of the projected point
        a = np.stack([e2[:, w] / det, -e2[:, u] / det])  # l1 = a . (p - p0)
        b = np.stack([-e1[:, w] / det, e1[:, u] / det])  # l2 = b . (p - p0)

        def affine(c: FloatArray, base: FloatArray) -> FloatArray:
            return np.stack([c[0], c[1], base - c[0] * p0[:, u] - c[1] * p0[:, w]])

        l1 = affine(a, np.zeros(len(p0)))
        l2 = affine(b, np.zeros(len(p0)))
        h = affine(l1[:2] * e1[:, axis] + l2[:2] * e2[:, axis], p0[:, axis])
        self._n = len(p0)
        self._w = np.concatenate([l1, l2, h], axis=1)  # (3, 3F)
        self._uw = (u, w)
        self._axis = axis

    def inside(self, points: FloatArray) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """(inside, grazing) for points (P, 3): grazing rays pass within rounding of an edge."""
        u, w = self._uw
        x = np.stack([points[:, u], points[:, w], np.ones(len(points))], axis=1)
        y = x @ self._w
        n = self._n
        l1, l2, h = y[:, :n], y[:, n : 2 * n], y[:, 2 * n :]
        l0 = 1.0 - l1 - l2
        ahead = h > points[:, self._axis : self._axis + 1]
        lmin = np.minimum(np.minimum(l0, l1), l2)
        hit = (lmin > 0.0) & ahead
        grazing = np.any((np.abs(lmin) <= _PARITY_EPS) & ahead, axis=1)
        return (np.count_nonzero(hit, axis=1) % 2 == 1), grazing


class CollisionModel:
    """Robot-to-bowl and robot-to-table clearance checks (see the module docstring).

    Args:
        kin: the robot's kinematics; ``check`` and ``clearances`` run ``kin.forward`` (its pose changes).
        bowl_vertices_m: (V, 3) bowl solid mesh vertices in the base frame [m].
        bowl_triangles: (F, 3) int vertex indices, outward counter-clockwise, closed.
        table_height_m: z of the table top in the base frame [m].
        spoon_margin_m, arm_margin_m: clearance required of every spoon / arm geom [m] (>= 0).
        spoon_bodies: bodies whose geoms are the spoon.
        arm_geoms: names of the arm link geoms checked.
        max_extra_margin_m: largest ``extra_margin_m`` accepted by ``check`` [m].

    Attributes:
        lipschitz_m_per_rad: (6,) [m/rad] motion bound per joint (module docstring).
        names: (G,) geom names checked, spoon first.
    """

    def __init__(
        self,
        kin: Kinematics,
        bowl_vertices_m: object,
        bowl_triangles: object,
        table_height_m: float,
        spoon_margin_m: float,
        arm_margin_m: float,
        spoon_bodies: Sequence[str] = SPOON_BODIES,
        arm_geoms: Sequence[str] = ARM_GEOMS,
        max_extra_margin_m: float = MAX_EXTRA_MARGIN_M,
    ) -> None:
        self.kin = kin
        model = kin.model
        v = np.asarray(bowl_vertices_m, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 4 or not np.all(np.isfinite(v)):
            raise ValueError(
                f"bowl_vertices_m must be (V, 3) finite metres with V >= 4, got shape {v.shape}: "
                "pass BowlGeometry.vertices_m + bowl origin"
            )
        t_raw = np.asarray(bowl_triangles)
        if t_raw.ndim != 2 or t_raw.shape[1] != 3 or t_raw.shape[0] < 4:
            raise ValueError(f"bowl_triangles must be (F, 3) vertex indices with F >= 4, got shape {t_raw.shape}")
        if not np.issubdtype(t_raw.dtype, np.integer):
            raise ValueError(f"bowl_triangles must hold integer vertex indices, got dtype {t_raw.dtype}")
        tri = t_raw.astype(np.int64)
        if tri.min() < 0 or tri.max() >= len(v):
            raise ValueError(
                f"bowl_triangles index vertices {tri.min()} .. {tri.max()} but there are {len(v)} vertices"
            )
        self.table_height_m = float(table_height_m)
        if not math.isfinite(self.table_height_m):
            raise ValueError(f"table_height_m must be finite, got {table_height_m!r}")
        self.spoon_margin_m = _nonneg(spoon_margin_m, "spoon_margin_m")
        self.arm_margin_m = _nonneg(arm_margin_m, "arm_margin_m")
        self.max_extra_margin_m = _nonneg(max_extra_margin_m, "max_extra_margin_m")

        # --- robot geoms -------------------------------------------------------------------------
        body_ids = []
        for b in spoon_bodies:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)
            if i < 0:
                raise ValueError(f"the robot model has no body named {b!r} (spoon_bodies)")
            body_ids.append(i)
        spoon = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in body_ids]
        if not spoon:
            raise ValueError(f"the spoon bodies {tuple(spoon_bodies)} have no geoms")
        arm = []
        for name in arm_geoms:
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
            if g < 0:
                raise ValueError(f"the robot model has no geom named {name!r} (arm_geoms)")
            arm.append(g)
        gid = np.array(spoon + arm, dtype=np.int64)
        self._gid = gid
        self.names = tuple(model.geom(int(g)).name or f"geom_{int(g)}" for g in gid)
        self._is_spoon = np.array([True] * len(spoon) + [False] * len(arm))
        self._base_margin = np.where(self._is_spoon, self.spoon_margin_m, self.arm_margin_m)
        n_geom = len(gid)
        types = [int(model.geom_type[g]) for g in gid]
        for name, t in zip(self.names, types, strict=True):
            if t not in _TYPE_NAMES:
                raise ValueError(
                    f"geom {name!r} has MuJoCo type {t}: only capsule, box, cylinder and sphere are supported"
                )
        self._types = types
        size = model.geom_size[gid].astype(np.float64)
        self._size = size
        # support along a world direction: |R^T d| . A + B + C * sqrt(1 - (R^T d)_z^2)
        self._supp_a = np.zeros((n_geom, 3))
        self._supp_b = np.zeros(n_geom)
        self._supp_c = np.zeros(n_geom)
        for j, t in enumerate(types):
            if t == _BOX:
                self._supp_a[j] = size[j]
            elif t == _CAPSULE:
                self._supp_a[j, 2], self._supp_b[j] = size[j, 1], size[j, 0]
            elif t == _CYLINDER:
                self._supp_a[j, 2], self._supp_c[j] = size[j, 1], size[j, 0]
            else:
                self._supp_b[j] = size[j, 0]

        # --- levels and fcl objects ------------------------------------------------------------------
        self._n_levels = math.ceil(self.max_extra_margin_m / LEVEL_STEP_M - 1e-9) + 1
        levels = np.arange(self._n_levels) * LEVEL_STEP_M
        tf = fcl.Transform()
        self._exact = [fcl.CollisionObject(self._shape(j, 0.0, 1.0), tf) for j in range(n_geom)]
        self._outer: list[list[fcl.CollisionObject]] = []
        self._inner: list[list[fcl.CollisionObject]] = []
        bound = np.zeros((self._n_levels, n_geom))
        for k, extra in enumerate(levels):
            outer, inner = [], []
            for j in range(n_geom):
                m = float(self._base_margin[j] + extra)
                o = fcl.CollisionObject(self._shape(j, m, 1.0), tf)
                outer.append(o)
                if types[j] in (_CAPSULE, _SPHERE):
                    inner.append(o)  # exact: the same object
                else:
                    inner.append(
                        fcl.CollisionObject(self._shape(j, m, 1.0 / math.sqrt(3 if types[j] == _BOX else 2)), tf)
                    )
                bound[k, j] = self._bounding_radius(j, m)
            self._outer.append(outer)
            self._inner.append(inner)
        self._bound_r = bound

        # --- bowl and table ---------------------------------------------------------------------------
        mesh = fcl.BVHModel()
        mesh.beginModel(len(tri), len(v))
        mesh.addSubModel(v, tri)
        mesh.endModel()
        self._bowl = fcl.CollisionObject(mesh, fcl.Transform())
        self._bowl_lo = v.min(axis=0)
        self._bowl_hi = v.max(axis=0)
        self._parity = [_RayParity(v, tri, 2), _RayParity(v, tri, 0)]
        self._creq = fcl.CollisionRequest()
        self._dreq = fcl.DistanceRequest()

        self.lipschitz_m_per_rad = self._lipschitz(bound[-1])
        # for the configuration-dependent bound: the six joints, which geoms each moves, each geom's radius
        self._joint_ids = np.array([int(np.flatnonzero(model.jnt_qposadr == i)[0]) for i in range(6)])
        moved = np.zeros((6, n_geom), dtype=bool)
        for col, g in enumerate(gid):
            body = int(model.geom_bodyid[g])
            while body > 0:
                first = int(model.body_jntadr[body])
                for jj in range(first, first + int(model.body_jntnum[body])):
                    moved[int(np.flatnonzero(self._joint_ids == jj)[0]), col] = True
                body = int(model.body_parentid[body])
        self._moved = moved
        self._radius0 = np.array([self._bounding_radius(j, 0.0) for j in range(n_geom)])
        self.lipschitz_m_per_rad.setflags(write=False)
        self._comp = self._components()
        self._n_comp = int(self._comp.max()) + 1

    # --- construction helpers ----------------------------------------------------------------------
    def _shape(self, j: int, m: float, corner: float) -> fcl.CollisionGeometry:
        """fcl shape of geom j grown by m: radius + m; box and cylinder flat faces + corner * m."""
        s, t = self._size[j], self._types[j]
        if t == _CAPSULE:
            return fcl.Capsule(s[0] + m, 2.0 * s[1])
        if t == _SPHERE:
            return fcl.Sphere(s[0] + m)
        if t == _BOX:
            return fcl.Box(*(2.0 * (s[:3] + corner * m)))
        return fcl.Cylinder(s[0] + corner * m, 2.0 * (s[1] + corner * m))

    def _bounding_radius(self, j: int, m: float) -> float:
        """Radius [m] of a sphere about the geom centre holding geom j's outer shape at margin m."""
        s, t = self._size[j], self._types[j]
        if t == _CAPSULE:
            return float(s[1] + s[0] + m)
        if t == _SPHERE:
            return float(s[0] + m)
        if t == _BOX:
            return float(np.linalg.norm(s[:3] + m))
        return float(math.hypot(s[0] + m, s[1] + m))

    def _components(self) -> NDArray[np.int64]:
        """(G,) label of each geom's connected component: geoms moving rigidly together whose level-0 outer
        shapes overlap (so they overlap at every configuration and every level)."""
        model = self.kin.model
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)

        def rigid_root(b: int) -> int:
            while b > 0 and int(model.body_jntnum[b]) == 0:
                b = int(model.body_parentid[b])
            return b

        n = len(self._gid)
        root = [rigid_root(int(model.geom_bodyid[g])) for g in self._gid]
        label = list(range(n))

        def find(i: int) -> int:
            while label[i] != i:
                i = label[i]
            return i

        objs = self._outer[0]
        for j, g in enumerate(self._gid):
            self._place(objs[j], data.geom_xpos[g], data.geom_xmat[g])
        for a in range(n):
            for b in range(a + 1, n):
                if root[a] == root[b] and fcl.collide(objs[a], objs[b], self._creq):
                    label[find(b)] = find(a)
        roots = sorted({find(i) for i in range(n)})
        return np.array([roots.index(find(i)) for i in range(n)], dtype=np.int64)

    def _lipschitz(self, radius_m: FloatArray) -> FloatArray:
        """(6,) bound [m/rad] per joint on the speed of any outer-shape point (module docstring)."""
        model = self.kin.model
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)  # q = 0; every quantity used is fixed in its body
        hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
        qadr_to_arm = {int(model.jnt_qposadr[j]): j for j in range(model.njnt)}
        arm_joint = [qadr_to_arm.get(i, -1) for i in range(6)]
        for i, j in enumerate(arm_joint):
            if j < 0 or int(model.jnt_type[j]) != hinge:
                raise ValueError(f"joint coordinate {i} of the robot model is not a hinge joint")
        lip = np.zeros(6)
        for col, g in enumerate(self._gid):
            chain = []  # arm joints acting on geom g, base to tip
            b = int(model.geom_bodyid[g])
            while b > 0:
                for j in range(int(model.body_jntadr[b]), int(model.body_jntadr[b]) + int(model.body_jntnum[b])):
                    if j in arm_joint:
                        chain.append(j)
                    else:
                        raise ValueError(
                            f"geom {self.names[col]!r} moves with joint {j}, not one of the six arm joints"
                        )
                b = int(model.body_parentid[b])
            chain.reverse()
            if not chain:
                continue
            c = data.geom_xpos[g]
            tail = float(np.linalg.norm(c - data.xanchor[chain[-1]])) + float(radius_m[col])
            for n, j in enumerate(chain):
                a, w = data.xanchor[j], data.xaxis[j]
                if n == len(chain) - 1:
                    r = c - a
                    reach = float(np.linalg.norm(r - np.dot(r, w) * w)) + float(radius_m[col])
                else:
                    r = data.xanchor[chain[n + 1]] - a
                    reach = float(np.linalg.norm(r - np.dot(r, w) * w))
                    for k in range(n + 1, len(chain) - 1):
                        reach += float(np.linalg.norm(data.xanchor[chain[k + 1]] - data.xanchor[chain[k]]))
                    reach += tail
                i = arm_joint.index(j)
                lip[i] = max(lip[i], reach)
        return lip

    # --- queries ----------------------------------------------------------------------------------------
    def _pose(self, q: object) -> tuple[FloatArray, FloatArray]:
        qa = np.asarray(q, dtype=np.float64)
        if qa.shape != (6,):
            raise ValueError(f"q must be the 6 joint angles [rad], got shape {qa.shape}")
        self.kin.forward(qa)
        return self.kin.data.geom_xpos[self._gid], self.kin.data.geom_xmat[self._gid]

    def _table_gap(self, pos: FloatArray, mat: FloatArray) -> FloatArray:
        """(G,) signed height [m] of each geom's lowest point above the table top."""
        rz = mat[:, 6:9]  # row z of each rotation: the world z axis in geom coordinates
        supp = np.einsum("ij,ij->i", np.abs(rz), self._supp_a)
        supp += self._supp_b + self._supp_c * np.sqrt(np.maximum(1.0 - rz[:, 2] ** 2, 0.0))
        return np.asarray(pos[:, 2] - supp - self.table_height_m)

    def _inside_bowl(self, points: FloatArray) -> NDArray[np.bool_]:
        """(P,) bool: point (P, 3) inside the bowl solid; a point whose every ray grazes an edge counts as inside."""
        inside, grazing = self._parity[0].inside(points)
        if np.any(grazing):
            alt, alt_grazing = self._parity[1].inside(points[grazing])
            inside[grazing] = alt | alt_grazing
        return inside

    def _place(self, obj: fcl.CollisionObject, pos: FloatArray, mat: FloatArray) -> None:
        obj.setRotation(mat.reshape(3, 3))
        obj.setTranslation(pos)

    def check(self, q: object, extra_margin_m: float = 0.0) -> str | None:
        """Is the robot at q clear of bowl and table by its margins?

        Args:
            q: (6,) joint angles [rad].
            extra_margin_m: added to both margins [m], 0 .. ``max_extra_margin_m`` (e.g. to cover the
                motion between the samples of a trajectory).

        Returns:
            None when every spoon geom is at least ``spoon_margin_m + extra_margin_m`` and every arm geom
            at least ``arm_margin_m + extra_margin_m`` from the bowl and the table (at most fcl's tolerance
            off); else a short reason naming the first offending pair, spoon first.
        """
        extra = float(extra_margin_m)
        if not (0.0 <= extra <= self.max_extra_margin_m + _LEVEL_EPS_M):
            raise ValueError(
                f"extra_margin_m must be in [0, {self.max_extra_margin_m}] m, got {extra_margin_m!r}: "
                "build the CollisionModel with a larger max_extra_margin_m"
            )
        k_out = min(math.ceil((extra - _LEVEL_EPS_M) / LEVEL_STEP_M), self._n_levels - 1)
        k_in = max(min(math.floor((extra + _LEVEL_EPS_M) / LEVEL_STEP_M), k_out), 0)
        pos, mat = self._pose(q)
        need = self._base_margin + extra
        low = self._table_gap(pos, mat) - need
        if low.min() < 0.0:
            j = int(np.argmin(low))
            return f"{self.names[j]} within {need[j]:.4f} m of the table (lowest point {low[j] + need[j]:+.4f} m)"
        gap = np.maximum(np.maximum(self._bowl_lo - pos, pos - self._bowl_hi), 0.0)
        near = np.flatnonzero(np.einsum("ij,ij->i", gap, gap) <= self._bound_r[k_out] ** 2)
        if near.size == 0:
            return None
        outer, inner, bowl, req = self._outer[k_out], self._inner[k_in], self._bowl, self._creq
        clean: list[int] = []  # near geoms whose outer shape touches no triangle
        ambiguous: list[int] = []  # outer touches, yet the exact distance is enough
        for j in near.tolist():
            o = outer[j]
            self._place(o, pos[j], mat[j])
            if fcl.collide(o, bowl, req):
                i = inner[j]
                if i is o:  # capsule or sphere exactly on its level: the outer shape is exact
                    return f"{self.names[j]} within {need[j]:.4f} m of the bowl"
                self._place(i, pos[j], mat[j])
                if fcl.collide(i, bowl, req):
                    return f"{self.names[j]} within {need[j]:.4f} m of the bowl"
                # between inner and outer (level rounding, box corners): the exact distance decides; the
                # exact geom lies inside the inner shape, so it touches no triangle here
                e = self._exact[j]
                self._place(e, pos[j], mat[j])
                if fcl.distance(e, bowl, self._dreq) < need[j]:
                    return f"{self.names[j]} within {need[j]:.4f} m of the bowl"
                ambiguous.append(j)
            else:
                clean.append(j)
        # No outer shape touches the bowl surface, but one may lie wholly inside the solid. A connected
        # union of surface-free shapes is wholly inside or wholly outside: it is outside when one member is
        # (a geom not near the bowl's box); else one centre decides (ray parity).
        test = ambiguous.copy()
        if clean:
            reaches_out = np.zeros(self._n_comp, dtype=bool)
            far = np.ones(len(self._gid), dtype=bool)
            far[near] = False
            reaches_out[self._comp[far]] = True
            touched = {int(self._comp[j]) for j in ambiguous}
            seen: set[int] = set()
            for j in clean:
                c = int(self._comp[j])
                if c in touched:
                    test.append(j)
                elif not reaches_out[c] and c not in seen:
                    seen.add(c)
                    test.append(j)
        if test:
            idx = np.array(test)
            inside = self._inside_bowl(pos[idx])
            if inside.any():
                return f"{self.names[int(idx[np.argmax(inside)])]} inside the bowl solid"
        return None

    def geom_clearances(self, q: object) -> tuple[FloatArray, FloatArray]:
        """Exact clearance [m] of every geom (``names`` order) to the bowl and to the table at q: (G,), (G,)."""
        pos, mat = self._pose(q)
        table = np.maximum(self._table_gap(pos, mat), 0.0)
        bowl = np.zeros(len(self._gid))
        for j, e in enumerate(self._exact):
            self._place(e, pos[j], mat[j])
            if fcl.collide(e, self._bowl, self._creq):
                continue
            bowl[j] = fcl.distance(e, self._bowl, self._dreq)
        inside = self._inside_bowl(pos)
        bowl[inside] = 0.0
        return bowl, table

    def slack_m(self, q: object) -> float:
        """Exact [m]: the smallest clearance to bowl or table minus the part's margin, over every
        part at q (6,) (negative: a margin is violated). ~1 ms: for rare fallbacks, not every tick."""
        bowl, table = self.geom_clearances(q)
        return float(np.min(np.minimum(bowl, table) - self._base_margin))

    def clearances(self, q: object) -> Clearances:
        """Exact clearances at q (6,) [rad], for reports (~1 ms: one ``fcl.distance`` per geom)."""
        bowl, table = self.geom_clearances(q)
        s = self._is_spoon
        rel = np.concatenate([bowl - self._base_margin, table - self._base_margin])
        k = int(np.argmin(rel))
        g = k % len(bowl)
        closest = f"{self.names[g]}-{'bowl' if k < len(bowl) else 'table'}"
        return Clearances(
            spoon_bowl_m=float(bowl[s].min()),
            spoon_table_m=float(table[s].min()),
            arm_bowl_m=float(bowl[~s].min()) if (~s).any() else math.inf,
            arm_table_m=float(table[~s].min()) if (~s).any() else math.inf,
            closest=closest,
        )

    def local_lipschitz_m_per_rad(self, q: object, reach_rad: FloatArray) -> FloatArray:
        """(6,) bound [m/rad] per joint on the speed of any robot point, valid for every
        configuration within ``reach_rad`` (6,) per joint of q (6,): each joint's largest
        distance from its axis to a geom it moves (at q, plus the geom's radius), grown by how
        far the joints beyond it can move those geoms within the box. Tighter than
        ``lipschitz_m_per_rad`` (which holds everywhere) by about 2-3x. Runs forward kinematics."""
        pos, _ = self._pose(q)
        d = self.kin.data
        rel = pos[None, :, :] - d.xanchor[self._joint_ids][:, None, :]  # (6, G, 3)
        along = np.einsum("igk,ik->ig", rel, d.xaxis[self._joint_ids])
        perp = np.sqrt(np.maximum(np.einsum("igk,igk->ig", rel, rel) - along * along, 0.0)) + self._radius0
        r = np.max(np.where(self._moved, perp, 0.0), axis=1)
        distal = self.lipschitz_m_per_rad * np.asarray(reach_rad)
        growth = np.concatenate([np.cumsum(distal[::-1])[::-1][1:], [0.0]])  # sum over the joints beyond
        return np.asarray(np.minimum(r + growth, self.lipschitz_m_per_rad))

    def sweep_bound_m(self, q_a: object, q_b: object) -> float:
        """Upper bound [m] on how far any point of any robot shape moves along the straight joint path q_a -> q_b."""
        a, b = np.asarray(q_a, dtype=np.float64), np.asarray(q_b, dtype=np.float64)
        if a.shape != (6,) or b.shape != (6,):
            raise ValueError(f"q_a and q_b must be 6 joint angles [rad] each, got shapes {a.shape} and {b.shape}")
        return float(self.lipschitz_m_per_rad @ np.abs(b - a))


def bare_query_seconds(model: CollisionModel, q: object, n: int = 2000) -> dict[str, FloatArray]:
    """Wall time [s] of n bare fcl calls between the spoon handle at configuration q (6,) and the
    bowl mesh: ``collide`` (with the margin-inflated shape) and exact ``distance``; plus one
    forward kinematics of the robot. The libraries' own cost, for benchmarks."""
    pos, mat = model._pose(q)
    j = model.names.index("spoon_handle") if "spoon_handle" in model.names else 0
    obj, exact = model._outer[0][j], model._exact[j]
    model._place(obj, pos[j], mat[j])
    model._place(exact, pos[j], mat[j])
    out = {"fcl_collide": np.empty(n), "fcl_distance": np.empty(n), "mj_kinematics": np.empty(n)}
    qa = np.asarray(q, dtype=np.float64)
    for i in range(n):
        t0 = time.perf_counter()
        fcl.collide(obj, model._bowl, model._creq)
        t1 = time.perf_counter()
        fcl.distance(exact, model._bowl, model._dreq)
        t2 = time.perf_counter()
        model.kin.forward(qa)
        t3 = time.perf_counter()
        out["fcl_collide"][i], out["fcl_distance"][i], out["mj_kinematics"][i] = t1 - t0, t2 - t1, t3 - t2
    return out
