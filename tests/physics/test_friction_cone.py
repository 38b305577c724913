"""Coulomb's friction cone in the dynamic trial's world (issue 8, item 3), checked against the world, not the model.

The theory: a body pushed along the table by a horizontal force F starts to slide when F > μ·m·g, whatever the
direction, and then feels a friction force of magnitude μ·m·g; a slab squeezed by two pads with normal force F_n
each stays put under a tangential load L (in the pads' plane) as long as L ≤ 2·μ·F_n and slips once L > 2·μ·F_n.

DART's boxed LCP bounds friction per tangent direction (a pyramid). Measured on this wheel (dartpy 6.20, dt 0.5 ms,
the trial's default; ``docs/friction.md`` has the table and the commands), slide onset / μmg of a 0.5 kg block:

    direction          0°     22.5°   30°     45°     67.5°
    "pyramid"         1.00    1.09    1.16    1.42    1.09
    "cone" (default)  1.00    1.00    1.00    1.00    1.00     (bisection resolution 0.4 %)

and the pinch: with the load along gravity both models drop the slab below μ* = L / (2 F_n) and hold it above (DART's
first tangent direction is the steepest-descent line of any non-horizontal contact plane); with the load at 45° in the
pads' plane (gravity + an equal horizontal push) the pyramid still holds at 0.9 μ*, the cone drops it.

Every scene is the trial's :class:`~sim.engine.DynamicScene` at the trial's default ``dt``; forces are applied with
:meth:`~sim.engine.DynamicScene.apply_object_force`, fingers driven with the servo commands the trial uses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from sim.engine import GRAVITY_M_S2, DynamicScene
from sim.geometry import make_pose
from sim.hands import get_hand
from sim.objects import prepare_object
from sim.trial_settings import TrialSettings

DT = TrialSettings().dt
DIRECTIONS_DEG = (0.0, 22.5, 45.0, 67.5)

BLOCK_EXTENTS_M = (0.10, 0.10, 0.04)  # low and wide: a push at its centre of mass cannot tip it (μ h / w ≪ 1)
BLOCK_MASS_KG = 0.5
MU_TABLE = 0.3

SLAB_EXTENTS_M = (0.03, 0.05, 0.05)  # 30 mm between the pads; pads centred on its centre of mass
SLAB_MASS_KG = 0.2
PAD_FORCE_N = 5.0  # servo force limit of each finger = the normal force of each pad


def _block_scene(friction: str = "cone") -> DynamicScene:
    obj = prepare_object(
        trimesh.creation.box(extents=BLOCK_EXTENTS_M),
        mass_kg=BLOCK_MASS_KG,
        mu_hand=0.5,
        mu_table=MU_TABLE,
        name="block",
    )
    hand = get_hand("parallel_jaw")
    scene = DynamicScene(
        obj, hand, make_pose([0.0, 0.0, 1.0]), hand.initial_joint_positions({}), dt=DT, friction=friction
    )
    scene.step(int(round(0.05 / DT)))  # settle on the table
    return scene


def _push(scene: DynamicScene, ratio: float, direction_deg: float, seconds: float) -> np.ndarray:
    """Push the block at its centre of mass with ``ratio`` × μ·m·g along ``direction_deg`` (world, horizontal) for
    ``seconds``; return its horizontal displacement (m)."""
    a = math.radians(direction_deg)
    force = ratio * MU_TABLE * BLOCK_MASS_KG * GRAVITY_M_S2 * np.array([math.cos(a), math.sin(a), 0.0])
    p0 = scene.object_com()
    scene.apply_object_force(force)
    scene.step(int(round(seconds / DT)))
    return (scene.object_com() - p0)[:2]


@pytest.mark.parametrize("direction_deg", DIRECTIONS_DEG)
def test_block_starts_to_slide_within_5_percent_of_mu_m_g(direction_deg):
    """0.95 μmg: the block stays (< 0.2 mm in 0.3 s); 1.05 μmg: it slides (theory: 0.05·μ·g·t²/2 = 1.7 mm)."""
    assert np.linalg.norm(_push(_block_scene(), 0.95, direction_deg, 0.3)) < 0.2e-3
    moved = _push(_block_scene(), 1.05, direction_deg, 0.3)
    assert np.linalg.norm(moved) > 1.0e-3


@pytest.mark.parametrize("direction_deg", DIRECTIONS_DEG)
def test_sliding_block_feels_mu_m_g(direction_deg):
    """Pushed with 1.5 μmg, the block's acceleration says the friction force is μmg (±5 %) in every direction.
    (Its direction is not checked: DART's box makes the block slide along the nearer pyramid edge.)"""
    scene = _block_scene()
    a = math.radians(direction_deg)
    push = 1.5 * MU_TABLE * BLOCK_MASS_KG * GRAVITY_M_S2 * np.array([math.cos(a), math.sin(a), 0.0])
    scene.apply_object_force(push)
    scene.step(int(round(0.05 / DT)))
    v0 = scene.object_velocity()[3:].copy()
    scene.step(int(round(0.1 / DT)))
    accel = (scene.object_velocity()[3:] - v0) / 0.1
    friction = BLOCK_MASS_KG * accel - push
    assert np.linalg.norm(friction[:2]) == pytest.approx(MU_TABLE * BLOCK_MASS_KG * GRAVITY_M_S2, rel=0.05)


def test_the_pyramid_model_resists_too_much_on_its_diagonal():
    """What the cone corrects: DART's box as is holds the block at 45° against 1.3 μmg (its capacity there: √2 μmg)."""
    assert np.linalg.norm(_push(_block_scene("pyramid"), 1.3, 45.0, 0.3)) < 0.2e-3


def _pinch(mu: float, diagonal: bool, friction: str = "cone") -> tuple[float, list[float]]:
    """Parallel jaw from above squeezes the slab at its centre of mass with PAD_FORCE_N per pad, lifts it 2 cm
    (gentle 0.25 m/s² ramp), then holds it 0.4 s — with, if ``diagonal``, a horizontal push m·g along the pads' plane
    (world +Y) from the hold's start, so the load on the pads is √2·m·g at 45°. Returns the slab's displacement in the
    pads' plane from before the lift to the end (m) and each pad's normal force (N) while squeezing on the table."""
    obj = prepare_object(
        trimesh.creation.box(extents=SLAB_EXTENTS_M), mass_kg=SLAB_MASS_KG, mu_hand=mu, mu_table=MU_TABLE, name="slab"
    )
    hand = get_hand("parallel_jaw")
    T_obj_hand = make_pose([0.0, 0.0, hand.tcp_z_m], Rotation.from_euler("x", math.pi))  # pads' centre on the COM
    scene = DynamicScene(
        obj, hand, T_obj_hand, hand.initial_joint_positions({"opening": 0.05}), dt=DT, friction=friction
    )
    n = len(scene.finger_joints)
    scene.set_finger_servo(np.full(n, -0.05), np.full(n, PAD_FORCE_N))  # close at 5 cm/s, push with PAD_FORCE_N
    scene.step(int(round(0.4 / DT)))
    links, others, _, normals, forces, _, _ = scene.hand_contacts()
    pad_forces = [
        float(
            sum(
                abs(f @ nrm)
                for link, other, f, nrm in zip(links, others, forces, normals)
                if link == pad and other == "object"
            )
        )
        for pad in ("left_finger", "right_finger")
    ]
    p0 = (np.linalg.inv(scene.hand_pose()) @ scene.object_pose())[:3, 3]
    ramp_s, accel = 0.2, 0.25
    for k in range(int(round(ramp_s / 0.005))):
        scene.set_hand_velocity(np.array([0.0, 0.0, accel * (k + 0.5) * 0.005]))
        scene.step(int(round(0.005 / DT)))
    scene.set_hand_velocity(np.array([0.0, 0.0, accel * ramp_s]))
    scene.step(int(round(0.3 / DT)))
    scene.set_hand_velocity(np.zeros(3))
    if diagonal:
        scene.apply_object_force(np.array([0.0, SLAB_MASS_KG * GRAVITY_M_S2, 0.0]))
    scene.step(int(round(0.4 / DT)))
    p1 = (np.linalg.inv(scene.hand_pose()) @ scene.object_pose())[:3, 3]
    # Slip is motion in the pads' plane (hand y, z); along the closing axis (hand x) the slab may drift between the
    # two independently force-limited fingers without slipping on either.
    return float(np.linalg.norm((p1 - p0)[1:])), pad_forces


@pytest.mark.parametrize("diagonal", [False, True], ids=["load-along-gravity", "load-at-45deg"])
def test_pinch_drops_the_slab_at_the_theoretical_mu(diagonal):
    """Theory: the pads hold while L ≤ 2 μ F_n, L = m g (or √2 m g at 45°); at 0.9 μ* the slab slips out (> 5 mm),
    at 1.1 μ* it stays (< 1 mm). The pads' normal force is the servo limit (±2 %)."""
    load = SLAB_MASS_KG * GRAVITY_M_S2 * (math.sqrt(2.0) if diagonal else 1.0)
    mu_star = load / (2.0 * PAD_FORCE_N)
    slip, pads = _pinch(0.9 * mu_star, diagonal)
    assert pads == pytest.approx([PAD_FORCE_N, PAD_FORCE_N], rel=0.02)
    assert slip > 5e-3
    slip, _ = _pinch(1.1 * mu_star, diagonal)
    assert slip < 1e-3


def test_the_pyramid_model_holds_a_diagonal_pinch_it_should_drop():
    """What the cone corrects at the fingers: at 45° DART's box holds the slab at 0.9 μ* (capacity √2 μ F_n per pad)."""
    mu_star = math.sqrt(2.0) * SLAB_MASS_KG * GRAVITY_M_S2 / (2.0 * PAD_FORCE_N)
    slip, _ = _pinch(0.9 * mu_star, True, friction="pyramid")
    assert slip < 1e-3
