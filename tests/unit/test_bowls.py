"""Bowl geometry: the FCL mesh and the MuJoCo boxes describe one solid, and the cavity is clear.

Tolerances (all in metres):

* ``AGREE_TOL_M = 1e-6``: the mesh and the union of boxes are the same solid by construction, so
  inside-mesh and inside-some-box must agree for every sampled point farther than 1 um from the mesh
  surface (points nearer are skipped; they are ~0.1 % of the samples).
* ``EXACT_TOL_M = 1e-9``: closed-form quantities (box corners on mesh vertices, the distance from a
  cavity point to the nearest box) must match to rounding.
* ``PARTICLE_RADIUS_M = 2e-3``: the smallest food particle; a particle of this radius anywhere in the
  cavity touches no box, and no gap between wall boxes lets it through (the wall has no gap at all).
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
import pytest

from imrl_ctrl.config import BowlConfig, ConfigError, available, load_bowl, parse_model
from imrl_ctrl.sim.bowls import BowlGeometry, add_bowl_to_body, make_bowl

BOWLS = available("bowls")
CIRCULAR = [b for b in BOWLS if load_bowl(b).shape == "circular"]
# (bowl, segments): every shipped bowl at the default, plus odd and extreme polygons for one bowl.
CASES = [(b, 32) for b in BOWLS] + [("white_circular", k) for k in (8, 13, 100)]

AGREE_TOL_M = 1e-6
EXACT_TOL_M = 1e-9
PARTICLE_RADIUS_M = 2e-3
N_POINTS = 20_000

# The bowl body is posed away from the world origin so that the test also checks the body frame.
BODY_POS = np.array([0.05, -0.33, 0.01])
BODY_YAW = 0.3


def _case_id(case: tuple[str, int]) -> str:
    return f"{case[0]}-K{case[1]}"


@functools.cache
def geometry(name: str, segments: int = 32) -> BowlGeometry:
    return make_bowl(load_bowl(name), segments=segments)


@functools.cache
def compiled(name: str, segments: int = 32) -> tuple[mujoco.MjModel, mujoco.MjData, list[str]]:
    """The bowl alone in a MuJoCo model, its body at (BODY_POS, yaw BODY_YAW)."""
    g = geometry(name, segments)
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(
        name="bowl", pos=BODY_POS.tolist(), quat=[math.cos(BODY_YAW / 2), 0.0, 0.0, math.sin(BODY_YAW / 2)]
    )
    names = add_bowl_to_body(
        body, g, contype=1, conaffinity=1, friction=(0.9, 0.005, 0.0001), rgba=g.config.color_rgba, name_prefix="b"
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data, names


def to_world(points_m: np.ndarray) -> np.ndarray:
    c, s = math.cos(BODY_YAW), math.sin(BODY_YAW)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return points_m @ rot.T + BODY_POS


def compiled_boxes(name: str, segments: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B, 3) centres, (B, 3, 3) rotations, (B, 3) half sizes of the compiled bowl geoms, world frame."""
    model, data, names = compiled(name, segments)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    assert all(model.geom_type[i] == mujoco.mjtGeom.mjGEOM_BOX for i in ids)
    return data.geom_xpos[ids].copy(), data.geom_xmat[ids].reshape(-1, 3, 3).copy(), model.geom_size[ids].copy()


def box_excess(points_world: np.ndarray, name: str, segments: int = 32) -> np.ndarray:
    """(N, B) per box: max over axes of |local coordinate| - half size (<= 0 inside the box)."""
    pos, rot, half = compiled_boxes(name, segments)
    local = np.einsum("nbi,bij->nbj", points_world[:, None, :] - pos[None], rot)
    return np.asarray((np.abs(local) - half[None]).max(axis=2))


def box_distance(points_world: np.ndarray, name: str, segments: int = 32) -> np.ndarray:
    """(N,) Euclidean distance from each point to the nearest compiled box (0 inside one)."""
    pos, rot, half = compiled_boxes(name, segments)
    local = np.einsum("nbi,bij->nbj", points_world[:, None, :] - pos[None], rot)
    return np.asarray(np.linalg.norm(np.maximum(np.abs(local) - half[None], 0.0), axis=2).min(axis=1))


def winding_and_near(g: BowlGeometry, points: np.ndarray, tol_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised winding number (N,) of the mesh at each point, and (N,) "within tol of a triangle".

    Winding number: sum of the triangles' signed solid angles (Van Oosterom-Strackee) / 4 pi; 1 inside
    a closed outward-oriented mesh, 0 outside. "Near" is conservative: within tol of a triangle's
    plane and of its bounding box.
    """
    v, f = g.vertices_m, g.triangles
    tri = v[f]  # (F, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    offset = np.einsum("fi,fi->f", normal, tri[:, 0])
    lo, hi = tri.min(axis=1) - tol_m, tri.max(axis=1) + tol_m
    wind = np.empty(len(points))
    for s in range(0, len(points), 1000):
        d = v[None, :, :] - points[s : s + 1000, None, :]  # (n, V, 3) point -> vertex
        ln = np.linalg.norm(d, axis=2)
        a, b, c = d[:, f[:, 0]], d[:, f[:, 1]], d[:, f[:, 2]]  # (n, F, 3) point -> triangle corners
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = np.moveaxis(a, 2, 0), np.moveaxis(b, 2, 0), np.moveaxis(c, 2, 0)
        la, lb, lc = ln[:, f[:, 0]], ln[:, f[:, 1]], ln[:, f[:, 2]]
        det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        ab, bc, ca = ax * bx + ay * by + az * bz, bx * cx + by * cy + bz * cz, cx * ax + cy * ay + cz * az
        wind[s : s + 1000] = np.arctan2(det, la * lb * lc + ab * lc + bc * la + ca * lb).sum(axis=1) / (2 * np.pi)
    pi, fi = np.nonzero(np.abs(points @ normal.T - offset[None]) < tol_m)
    in_bb = np.all((points[pi] >= lo[fi]) & (points[pi] <= hi[fi]), axis=1)
    near = np.zeros(len(points), dtype=bool)
    near[pi[in_bb]] = True
    return wind, near


def bbox_points(g: BowlGeometry, n: int, seed: int, margin_m: float = 0.002) -> tuple[np.ndarray, float]:
    """(n, 3) uniform points in the bowl's bounding box grown by margin, and that box's volume."""
    lo = g.vertices_m.min(axis=0) - margin_m
    hi = g.vertices_m.max(axis=0) + margin_m
    pts = np.random.default_rng(seed).uniform(lo, hi, size=(n, 3))
    return pts, float(np.prod(hi - lo))


# --- the mesh --------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", CASES, ids=_case_id)
def test_mesh_is_closed_oriented_manifold(case: tuple[str, int]) -> None:
    g = geometry(*case)
    v, f = g.vertices_m, g.triangles
    k = g.sides
    assert v.dtype == np.float64 and v.shape == (4 * k + 2, 3)
    assert f.dtype == np.int32 and f.shape == (8 * k, 3)
    assert set(np.unique(f)) == set(range(len(v))), "every vertex is used"
    # no degenerate triangles: distinct indices and non-zero area
    assert np.all((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0]))
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert area.min() > 1e-9
    # each directed edge once, and its reverse once: every undirected edge in exactly 2 triangles
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    as_set = {tuple(e) for e in directed.tolist()}
    assert len(as_set) == len(directed), "a directed edge repeats: inconsistent orientation"
    assert all((b, a) in as_set for a, b in as_set), "an edge has only one triangle: not closed"
    undirected, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2)
    assert len(v) - len(undirected) + len(f) == 2, "Euler characteristic of a sphere (genus 0)"
    # outward: positive signed volume, equal to the analytic N-gon/square solid
    assert g.solid_volume_m3 > 0
    assert g.solid_volume_m3 == pytest.approx(g.analytic_solid_volume_m3, rel=1e-9)
    cfg = g.config
    outer = k * (cfg.inner_radius_m + cfg.wall_thickness_m) ** 2 * math.tan(math.pi / k)
    inner = k * cfg.inner_radius_m**2 * math.tan(math.pi / k)
    expected = outer * (cfg.wall_thickness_m + cfg.depth_m) - inner * cfg.depth_m
    assert g.solid_volume_m3 == pytest.approx(expected, rel=1e-9)
    assert g.volume_m3 == pytest.approx(inner * cfg.depth_m, rel=1e-12)
    # the frame: outer bottom face at z = 0 centred on the axis, rim at t + depth
    assert v[:, 2].min() == 0.0 and v[:, 2].max() == pytest.approx(cfg.wall_thickness_m + cfg.depth_m, abs=1e-15)
    assert np.allclose(v[:, :2].mean(axis=0), 0.0, atol=1e-12)


@pytest.mark.parametrize("name", CIRCULAR)
def test_polygon_circumscribes_the_circle(name: str) -> None:
    g = geometry(name)
    r = g.config.inner_radius_m
    ang = np.linspace(0.0, 2.0 * np.pi, 3600, endpoint=False)
    circle = r * np.column_stack([np.cos(ang), np.sin(ang)])
    d = g.inner_boundary_distance(circle)
    assert d.min() >= -EXACT_TOL_M, "the inner circle lies inside the inner polygon"
    assert d.min() <= EXACT_TOL_M, "and touches it (edges tangent to the circle)"
    k = g.sides
    assert g.volume_m3 / g.config.volume_m3 == pytest.approx(k * math.tan(math.pi / k) / math.pi, rel=1e-12)


# --- the boxes against the mesh --------------------------------------------------------------------


@pytest.mark.parametrize("case", CASES, ids=_case_id)
def test_boxes_and_mesh_are_the_same_solid(case: tuple[str, int]) -> None:
    g = geometry(*case)
    n = N_POINTS if case[1] == 32 else N_POINTS // 4
    pts, box_volume = bbox_points(g, n, seed=1)
    wind, near = winding_and_near(g, pts, AGREE_TOL_M)
    # the winding number of a closed mesh is 0 or 1 away from its surface
    assert np.all((np.abs(wind[~near]) < 1e-6) | (np.abs(wind[~near] - 1.0) < 1e-6))
    in_mesh = wind > 0.5
    excess = box_excess(to_world(pts), *case).min(axis=1)
    in_boxes = excess <= 0.0
    disagree = (in_mesh != in_boxes) & ~near
    assert not disagree.any(), f"{disagree.sum()} points disagree, e.g. {pts[disagree][:3]}"
    assert near.mean() < 0.01
    # Monte Carlo volume of the union of boxes vs the mesh's exact volume: within 5 % at 20k points
    # (binomial std ~1.5 %; seed 1 gives -1.2 .. -2.5 %), within 4 std for the 5k-point extra polygons
    frac = in_boxes.mean()
    sigma = math.sqrt(frac * (1.0 - frac) / n) / frac
    mc_volume = frac * box_volume
    assert mc_volume == pytest.approx(g.solid_volume_m3, rel=0.05 if n == N_POINTS else 4.0 * sigma)


@pytest.mark.parametrize("case", CASES, ids=_case_id)
def test_wall_boxes_meet_exactly_at_the_outer_corners(case: tuple[str, int]) -> None:
    g = geometry(*case)
    walls = [p for p in g.pieces if p.role == "wall"]
    outer = g.polygon_vertices_xy(g.outer_apothem_m)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    corners_xy = np.concatenate([(p.center_m + (signs * p.half_size_m) @ p.rotation.T)[:, :2] for p in walls])
    # every outer polygon vertex is a corner of some wall box: the outer surface has no notch
    gap = np.linalg.norm(corners_xy[None, :, :] - outer[:, None, :], axis=2).min(axis=1)
    assert gap.max() < EXACT_TOL_M
    # along the line through each joint (a polygon vertex) the whole wall thickness is inside a box,
    # from the floor to the rim, so no particle of any size passes: the gap is 0 (>= 2 mm needed)
    inner = g.polygon_vertices_xy(g.inner_apothem_m)
    s = np.linspace(1e-7, 1.0 - 1e-7, 11)
    z = np.linspace(1e-7, g.rim_height_m - 1e-7, 11)
    line = inner[:, None, :] + s[None, :, None] * (outer - inner)[:, None, :]  # (K, 11, 2)
    pts = np.column_stack([np.repeat(line.reshape(-1, 2), len(z), axis=0), np.tile(z, line.size // 2)])
    assert np.all(box_excess(to_world(pts), *case).min(axis=1) <= 0.0)


# --- the cavity ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BOWLS)
def test_particle_in_the_cavity_touches_no_box(name: str) -> None:
    g = geometry(name)
    r_max = np.abs(g.polygon_vertices_xy(g.inner_apothem_m)).max()  # half side of the cavity's xy box
    rng = np.random.default_rng(2)
    pts = np.column_stack(
        [rng.uniform(-r_max, r_max, (N_POINTS, 2)), rng.uniform(g.inner_bottom_z_m, g.rim_height_m, N_POINTS)]
    )
    pts = pts[g.inside_cavity(pts)]
    assert len(pts) > N_POINTS // 2
    clearance = np.minimum(g.inner_boundary_distance(pts[:, :2]), pts[:, 2] - g.inner_bottom_z_m)
    dist = box_distance(to_world(pts), name)
    # no box intrudes into the cavity, and the boxes reach its walls and floor: exactly the clearance
    np.testing.assert_allclose(dist, clearance, atol=EXACT_TOL_M, rtol=0)
    assert np.all(dist[clearance >= PARTICLE_RADIUS_M] >= PARTICLE_RADIUS_M - EXACT_TOL_M)


@pytest.mark.parametrize("name", BOWLS)
def test_mujoco_sees_a_clear_cavity(name: str) -> None:
    """A 2 mm free sphere: no contact with clearance, contact when pushed 0.5 mm into the wall/floor."""
    g = geometry(name)
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="bowl")
    add_bowl_to_body(body, g, contype=1, conaffinity=1, friction=(1.0, 0.005, 0.0001), rgba=(1, 1, 1, 1))
    ball = spec.worldbody.add_body(name="ball")
    ball.add_freejoint()
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[PARTICLE_RADIUS_M, 0, 0], contype=1, conaffinity=1)
    model = spec.compile()
    data = mujoco.MjData(model)
    r, t = g.inner_apothem_m, g.inner_bottom_z_m
    z_mid = (t + g.rim_height_m) / 2
    half_edge = r * math.tan(math.pi / g.sides)
    rng = np.random.default_rng(3)

    def ncon(centre: np.ndarray) -> int:
        data.qpos[:3] = centre
        mujoco.mj_forward(model, data)
        return int(data.ncon)

    for gap, touching in ((0.5e-3, False), (-0.5e-3, True)):
        reach = PARTICLE_RADIUS_M + gap  # centre distance to the nearest wall face or the floor
        # on the floor, well away from the walls
        xy = rng.uniform(-r, r, (400, 2))
        xy = xy[g.inner_boundary_distance(xy) > PARTICLE_RADIUS_M + 1e-3][:50]
        for p in xy:
            assert (ncon(np.array([*p, t + reach])) > 0) == touching
        # against wall face j (any j), mid-depth, away from its ends
        for j in rng.integers(0, g.sides, 50):
            n = g.edge_normals[j]
            u = rng.uniform(-0.5, 0.5) * half_edge
            p = (r - reach) * n + u * np.array([-n[1], n[0]])
            assert (ncon(np.array([*p, z_mid])) > 0) == touching
        # in every inner corner (a joint between wall boxes), at distance reach from both faces
        for v in g.polygon_vertices_xy(r):
            p = v - v / np.linalg.norm(v) * reach / math.cos(math.pi / g.sides)
            assert (ncon(np.array([*p, z_mid])) > 0) == touching
        # below a joint at the floor edge (wall, floor and floor-strip boxes meet)
        for v in g.polygon_vertices_xy(r):
            p = v - v / np.linalg.norm(v) * reach / math.cos(math.pi / g.sides)
            assert (ncon(np.array([*p, t + reach])) > 0) == touching


@pytest.mark.parametrize("name", BOWLS)
def test_mj_ray_hits_the_inner_wall_where_the_geometry_says(name: str) -> None:
    g = geometry(name)
    model, data, _ = compiled(name)
    rng = np.random.default_rng(4)
    geomid = np.zeros(1, dtype=np.int32)
    n = g.edge_normals
    r = g.inner_apothem_m
    for _ in range(100):
        p = np.array([*rng.uniform(-0.5, 0.5, 2) * r, rng.uniform(g.inner_bottom_z_m + 1e-3, g.rim_height_m - 1e-3)])
        a = rng.uniform(0.0, 2.0 * np.pi)
        u = np.array([math.cos(a), math.sin(a)])
        un = n @ u
        expected = float(np.min((r - n[un > 0] @ p[:2]) / un[un > 0]))
        c, s = math.cos(BODY_YAW), math.sin(BODY_YAW)
        u_world = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], 0.0])
        hit = mujoco.mj_ray(model, data, to_world(p[None])[0], u_world, None, True, -1, geomid)
        assert hit == pytest.approx(expected, abs=EXACT_TOL_M)
        assert "_wall_" in mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(geomid[0]))


@pytest.mark.parametrize("name", BOWLS)
def test_just_outside_the_wall_is_not_cavity(name: str) -> None:
    g = geometry(name)
    rng = np.random.default_rng(5)
    outer = g.polygon_vertices_xy(g.outer_apothem_m)
    e = rng.integers(0, g.sides, 2000)
    s = rng.uniform(0.0, 1.0, 2000)[:, None]
    on_outer = outer[e - 1] + s * (outer[e] - outer[e - 1])  # edge e runs from vertex e-1 to vertex e
    xy = on_outer + 1e-3 * g.edge_normals[e]
    pts = np.column_stack([xy, rng.uniform(-0.01, g.rim_height_m + 0.01, 2000)])
    assert not g.inside_cavity(pts).any()
    d = g.inner_boundary_distance(xy)
    assert np.all(d <= -(g.config.wall_thickness_m + 1e-3) + EXACT_TOL_M)
    assert np.all(box_distance(to_world(pts), name) >= 1e-3 - EXACT_TOL_M), "and outside every box"


@pytest.mark.parametrize("name", BOWLS)
def test_hand_picked_points(name: str) -> None:
    g = geometry(name)
    r, t, h = g.inner_apothem_m, g.inner_bottom_z_m, g.rim_height_m
    cfg = g.config
    assert t == cfg.wall_thickness_m and h == pytest.approx(cfg.wall_thickness_m + cfg.depth_m)
    mid = (t + h) / 2
    pts = np.array(
        [
            [0.0, 0.0, mid],  # centre
            [r - 5e-4, 0.0, mid],  # 0.5 mm inside the wall face with normal +x
            [0.0, -(r - 5e-4), t + 1e-4],  # 0.5 mm inside the -y face, 0.1 mm above the floor
            [r + cfg.wall_thickness_m / 2, 0.0, mid],  # in the wall
            [r + cfg.wall_thickness_m + 0.01, 0.0, mid],  # outside the bowl
            [0.0, 0.0, h + 1e-3],  # above the rim
            [0.0, 0.0, h],  # at the rim height: not strictly below
            [0.0, 0.0, t],  # on the floor: not strictly above
            [0.0, 0.0, t / 2],  # in the bottom slab
            [r, 0.0, mid],  # on the wall face
        ]
    )
    expected_in = [True, True, True, False, False, False, False, False, False, False]
    assert g.inside_cavity(pts).tolist() == expected_in
    d = g.inner_boundary_distance(pts[:, :2])
    expected_d = [r, 5e-4, 5e-4, -cfg.wall_thickness_m / 2, -(cfg.wall_thickness_m + 0.01), r, r, r, r, 0.0]
    np.testing.assert_allclose(d, expected_d, atol=EXACT_TOL_M)
    # beyond an inner corner the distance is to the corner itself, not to an edge line
    corner = g.polygon_vertices_xy(r)[0]
    beyond = corner * (1 + 0.01 / np.linalg.norm(corner))
    assert g.inner_boundary_distance(beyond)[0] == pytest.approx(-0.01, abs=EXACT_TOL_M)
    # single points and bad shapes
    assert g.inside_cavity([0.0, 0.0, mid]).tolist() == [True]
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        g.inside_cavity(np.zeros((4, 2)))


# --- construction, MuJoCo and FCL -----------------------------------------------------------------


def test_segments_below_8_rejected() -> None:
    cfg = load_bowl("white_circular")
    for bad in (7, 4, 0, -3):
        with pytest.raises(ValueError, match="segments"):
            make_bowl(cfg, segments=bad)
    assert make_bowl(cfg, segments=8).sides == 8
    assert make_bowl(load_bowl("transparent_square"), segments=64).sides == 4  # square ignores it


@pytest.mark.parametrize("name", BOWLS)
def test_add_bowl_to_body_names_and_properties(name: str) -> None:
    g = geometry(name)
    model, _, names = compiled(name)
    assert len(names) == len(g.pieces) == model.ngeom and len(set(names)) == len(names)
    n_floor = sum(p.role == "floor" for p in g.pieces)
    assert names[:n_floor] == [f"b_floor_{i:02d}" for i in range(n_floor)]
    assert names[n_floor:] == [f"b_wall_{i:02d}" for i in range(g.sides)]
    assert (model.geom_contype == 1).all() and (model.geom_conaffinity == 1).all()
    np.testing.assert_allclose(model.geom_friction, [[0.9, 0.005, 0.0001]] * model.ngeom)
    np.testing.assert_allclose(model.geom_rgba, [g.config.color_rgba] * model.ngeom, atol=1e-7)
    if g.config.shape == "square":
        assert len(g.pieces) == 5 and n_floor == 1
    else:
        assert n_floor <= 1 + g.sides
    # pieces in the bowl frame equal the compiled geoms in the body frame
    for piece, i in zip(g.pieces, range(model.ngeom), strict=True):
        np.testing.assert_allclose(model.geom_size[i], piece.half_size_m, atol=1e-15)
        np.testing.assert_allclose(model.geom_pos[i], piece.center_m, atol=1e-15)


def test_pieces_and_arrays_are_read_only() -> None:
    g = geometry("white_circular")
    for arr in (g.vertices_m, g.triangles, g.pieces[0].center_m, g.pieces[0].half_size_m, g.pieces[0].quat_wxyz):
        with pytest.raises(ValueError):
            arr[0] = 0
    with pytest.raises(AttributeError):
        g.rim_height_m = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("name", BOWLS)
def test_fcl_loads_the_mesh(name: str) -> None:
    fcl = pytest.importorskip("fcl")
    g = geometry(name)
    mesh = fcl.BVHModel()
    mesh.beginModel(len(g.vertices_m), len(g.triangles))
    mesh.addSubModel(g.vertices_m, g.triangles)
    mesh.endModel()
    bowl = fcl.CollisionObject(mesh, fcl.Transform())
    mid = (g.inner_bottom_z_m + g.rim_height_m) / 2

    def hits(x: float, z: float) -> bool:
        ball = fcl.CollisionObject(fcl.Sphere(PARTICLE_RADIUS_M), fcl.Transform(np.array([x, 0.0, z])))
        return bool(fcl.collide(bowl, ball, fcl.CollisionRequest(), fcl.CollisionResult()))

    r = g.inner_apothem_m
    assert not hits(0.0, mid)
    assert not hits(r - PARTICLE_RADIUS_M - 5e-4, mid)
    assert hits(r - PARTICLE_RADIUS_M + 5e-4, mid)
    assert hits(0.0, g.inner_bottom_z_m + PARTICLE_RADIUS_M - 5e-4)
    assert not hits(0.0, g.inner_bottom_z_m + PARTICLE_RADIUS_M + 5e-4)


# --- config ------------------------------------------------------------------------------------------


def test_bowl_config_unknown_key_is_named() -> None:
    data = load_bowl("white_circular").model_dump()
    data["color_rgba"] = list(data["color_rgba"])
    assert parse_model(BowlConfig, data, "x.yaml").name == "white_circular"
    bad = {**data, "colour": [1.0, 1.0, 1.0, 1.0]}
    with pytest.raises(ConfigError) as err:
        parse_model(BowlConfig, bad, "x.yaml")
    msg = str(err.value)
    assert "x.yaml" in msg and "'colour'" in msg and "valid keys" in msg
    for key in BowlConfig.model_fields:
        assert key in msg
