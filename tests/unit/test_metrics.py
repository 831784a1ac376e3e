"""Scoop metrics: in-spoon and in-bowl masks on hand-built states, scoop outcomes, run summary."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from numpy.typing import NDArray

from imrl_ctrl.config import MetricsConfig, load_bowl
from imrl_ctrl.sim.bowls import BowlGeometry, make_bowl
from imrl_ctrl.sim.metrics import RESTING_SPEED_M_S, ScoopResult, in_bowl, in_spoon, score_scoop, summarize
from imrl_ctrl.sim.robot import SPOON_DISH_MAX_M, SPOON_DISH_MIN_M

R = 0.005  # particle radius [m]
LO, HI = SPOON_DISH_MIN_M, SPOON_DISH_MAX_M
# dish frame: x is the floor normal (floor at x = LO[0]), y across the dish, z from the back wall to the lip
CENTRE_YZ = (0.5 * (LO[1] + HI[1]), 0.5 * (LO[2] + HI[2]))


def _rot(axis: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    """Rodrigues rotation matrix."""
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def _spoon(local: list[list[float]], speeds: list[float] | None = None, *, pos=None, rot=None) -> NDArray[np.bool_]:
    """in_spoon for particles given in the dish frame (mapped to the world by pos, rot)."""
    loc = np.array(local, dtype=np.float64)
    pos = np.zeros(3) if pos is None else np.asarray(pos, dtype=np.float64)
    rot = np.eye(3) if rot is None else rot
    world = pos + loc @ rot.T
    n = loc.shape[0]
    vel = np.zeros((n, 3))
    if speeds is not None:
        vel[:, 0] = speeds  # speed along world x
    return in_spoon(world, vel, np.full(n, R), pos, rot)


ON_FLOOR = [LO[0] + R, *CENTRE_YZ]


# --- in_spoon -----------------------------------------------------------------------------------


def test_particle_resting_on_the_dish_floor_counts() -> None:
    assert _spoon([ON_FLOOR]).tolist() == [True]


def test_moving_particle_does_not_count() -> None:
    mask = _spoon([ON_FLOOR, ON_FLOOR, ON_FLOOR], speeds=[0.5, RESTING_SPEED_M_S, 0.9 * RESTING_SPEED_M_S])
    assert mask.tolist() == [False, False, True]


@pytest.mark.parametrize(
    ("y", "z", "expected"),
    [
        (HI[1] + 0.02, CENTRE_YZ[1], False),  # beside the dish
        (LO[1] - 0.02, CENTRE_YZ[1], False),  # beside, other side
        (CENTRE_YZ[0], HI[2] + 2 * R, False),  # past the lip
        (CENTRE_YZ[0], LO[2] - 2 * R, False),  # behind the back wall
        (HI[1] + 0.4 * R, CENTRE_YZ[1], True),  # within half a radius of the side wall
        (HI[1] + 0.6 * R, CENTRE_YZ[1], False),  # just beyond it
        (CENTRE_YZ[0], LO[2] + R, True),  # against the back wall
    ],
)
def test_footprint_of_the_dish(y: float, z: float, expected: bool) -> None:
    assert _spoon([[LO[0] + R, y, z]]).tolist() == [expected]


@pytest.mark.parametrize(
    ("height", "expected"),
    [
        (R, True),  # on the floor
        (3.0 * R, True),  # second layer of heaped food
        (4.0 * R, True),  # the top of the allowance (two diameters over the floor)
        (4.5 * R, False),
        (0.05, False),  # high above
        (-0.4 * R, True),  # sunk into the floor by contact penetration
        (-R, False),  # below the dish
    ],
)
def test_height_over_the_dish_floor(height: float, expected: bool) -> None:
    assert _spoon([[LO[0] + height, *CENTRE_YZ]]).tolist() == [expected]


def test_mixed_radii_use_each_particles_own_radius() -> None:
    local = np.array([[LO[0] + 3.5 * R, *CENTRE_YZ]] * 2)
    radii = np.array([R, 0.5 * R])  # 3.5 R is within 4 r of the big one, beyond 4 r of the small one
    mask = in_spoon(local, np.zeros((2, 3)), radii, np.zeros(3), np.eye(3))
    assert mask.tolist() == [True, False]


def test_rotated_and_translated_dish_frame() -> None:
    local = [
        ON_FLOOR,
        [LO[0] + 3 * R, CENTRE_YZ[0], HI[2] - R],
        [LO[0] + R, HI[1] + 0.02, CENTRE_YZ[1]],
        [0.05, *CENTRE_YZ],
    ]
    expected = [True, True, False, False]
    rot = _rot(np.array([0.3, -1.0, 0.6]), 2.1)
    pos = np.array([0.31, -0.22, 0.17])
    assert _spoon(local).tolist() == expected
    assert _spoon(local, pos=pos, rot=rot).tolist() == expected
    # the frame matters: the same world points read in the unrotated frame are not in the dish
    world = pos + np.array(local) @ rot.T
    assert not in_spoon(world, np.zeros((4, 3)), np.full(4, R), pos, np.eye(3)).any()


def test_in_spoon_of_no_particles_is_empty() -> None:
    mask = in_spoon(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(3), np.eye(3))
    assert mask.shape == (0,)


# --- in_bowl ------------------------------------------------------------------------------------

ORIGIN = np.array([0.15, -0.30, 0.0])


@functools.cache
def _bowl() -> BowlGeometry:
    return make_bowl(load_bowl("white_circular"))


def _in_bowl(local: list[list[float]]) -> list[bool]:
    pts = ORIGIN + np.array(local, dtype=np.float64)
    return in_bowl(pts, np.full(len(local), R), _bowl(), ORIGIN).tolist()


def test_in_bowl_centre_in_far_out() -> None:
    b = _bowl()
    assert _in_bowl([[0.0, 0.0, b.inner_bottom_z_m + R], [0.5, 0.0, 0.03], [0.0, -0.4, 0.03]]) == [True, False, False]


def test_in_bowl_on_the_rim_counts() -> None:
    b = _bowl()
    t = b.config.wall_thickness_m
    on_rim = b.inner_apothem_m + 0.5 * t  # over the middle of the wall (edge normal n_0 is +x)
    pts = [[on_rim, 0.0, b.rim_height_m + R], [0.0, -on_rim, b.rim_height_m + R]]
    assert _in_bowl(pts) == [True, True]


def test_in_bowl_outside_the_outer_wall_by_more_than_a_radius_is_out() -> None:
    b = _bowl()
    outer = b.outer_apothem_m
    z = 0.5 * b.rim_height_m
    assert _in_bowl([[outer + 0.5 * R, 0.0, z], [outer + 1.5 * R, 0.0, z]]) == [True, False]


def test_in_bowl_below_the_table_is_out() -> None:
    assert _in_bowl([[0.0, 0.0, -0.02], [0.0, 0.0, -0.005]]) == [False, True]


def test_in_bowl_is_relative_to_the_bowl_origin() -> None:
    pts = np.array([[0.0, 0.0, 0.02]])  # the world origin, far from the bowl at ORIGIN
    assert in_bowl(pts, np.array([R]), _bowl(), ORIGIN).tolist() == [False]
    assert in_bowl(pts, np.array([R]), _bowl(), np.zeros(3)).tolist() == [True]


# --- score_scoop --------------------------------------------------------------------------------

CFG = MetricsConfig()  # min 2 particles, 1 spilled particle is a spill, 15 N
N = 10
V_EACH, V_BOWL = 1e-6, 5e-4


def _mask(*idx: int) -> NDArray[np.bool_]:
    m = np.zeros(N, dtype=bool)
    m[list(idx)] = True
    return m


def _score(
    scooped: tuple[int, ...] = (0, 1, 2),
    outside: tuple[int, ...] = (),
    before: tuple[int, ...] = (),
    force: float = 5.0,
    arm: bool = False,
    completed: bool = True,
    index: int = 0,
) -> ScoopResult:
    return score_scoop(
        index,
        scooped=_mask(*scooped),
        outside_bowl=_mask(*outside),
        outside_before=_mask(*before),
        volume_each_m3=V_EACH,
        bowl_volume_m3=V_BOWL,
        max_spoon_bowl_force_n=force,
        arm_contact=arm,
        cfg=CFG,
        duration_s=3.0,
        completed=completed,
    )


def test_score_success() -> None:
    r = _score()
    assert r.outcome == "success" and r.success
    assert r.scooped_count == 3 and r.enough and not r.spill and not r.collision
    assert r.scooped_fraction == pytest.approx(3 * V_EACH / V_BOWL)
    assert r.as_dict()["outcome"] == "success"


def test_score_too_little() -> None:
    r = _score(scooped=(0,))
    assert r.outcome == "too_little" and not r.success and not r.enough
    assert _score(scooped=(0, 1)).outcome == "success"  # exactly the minimum is enough


def test_score_spilled() -> None:
    r = _score(outside=(7, 8))
    assert r.outcome == "spilled" and r.spill and r.spilled_count == 2 and not r.success


def test_pre_existing_outside_particles_are_not_this_scoops_spill() -> None:
    r = _score(outside=(7, 8), before=(7, 8))
    assert r.spilled_count == 0 and not r.spill and r.outcome == "success"
    r2 = _score(outside=(6, 7, 8), before=(7, 8))
    assert r2.spilled_count == 1 and r2.outcome == "spilled"


def test_scooped_particles_outside_the_bowl_footprint_are_not_spill() -> None:
    r = _score(scooped=(0, 1, 2), outside=(0, 1, 2))  # the spoon is held beside the bowl
    assert r.spilled_count == 0 and r.outcome == "success"


def test_collision_by_spoon_bowl_force() -> None:
    r = _score(force=CFG.spoon_bowl_force_n + 0.1)
    assert r.outcome == "collision_spoon" and r.collision and not r.arm_contact and not r.success
    assert _score(force=CFG.spoon_bowl_force_n).outcome == "success"  # the threshold itself is allowed


def test_collision_by_arm_contact() -> None:
    r = _score(arm=True)
    assert r.outcome == "collision_arm" and r.collision and not r.success
    assert _score(arm=True, force=100.0).outcome == "collision_arm"


def test_collision_takes_precedence_over_spill_and_too_little() -> None:
    r = _score(scooped=(), outside=(5,), force=50.0)
    assert r.outcome == "collision_spoon" and r.spill and not r.enough


def test_incomplete_scoop() -> None:
    r = _score(completed=False)
    assert r.outcome == "incomplete" and not r.success and not r.completed
    assert _score(completed=False, arm=True).outcome == "incomplete"


# --- summarize ----------------------------------------------------------------------------------


def test_summarize_computes_rates_and_afs() -> None:
    results = [
        _score(index=0),  # success, 3 scooped
        _score(index=1, scooped=(0,)),  # too little, 1
        _score(index=2, outside=(9,)),  # spilled, 3
        _score(index=3, force=40.0),  # collision, 3
        _score(index=4, scooped=(0, 1), completed=False),  # incomplete, 2
    ]
    m = summarize(results)
    assert m.scoops == 5
    assert m.sur == pytest.approx(1 / 5)
    assert m.sfr == pytest.approx(3 / 5)  # too little, spilled, incomplete
    assert m.collision_rate == pytest.approx(1 / 5)
    assert m.afs == pytest.approx((3 + 1 + 3 + 3 + 2) * V_EACH / V_BOWL)
    assert m.as_dict()["sur"] == pytest.approx(0.2)


def test_summarize_all_successes() -> None:
    m = summarize([_score(index=i) for i in range(4)])
    assert (m.sur, m.sfr, m.collision_rate) == (1.0, 0.0, 0.0)


def test_summarize_empty_raises() -> None:
    with pytest.raises(ValueError, match="no scoops"):
        summarize([])
