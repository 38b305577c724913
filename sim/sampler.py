"""Grasp candidates by OpenRAVE's geometric sampler (Berenson et al., Humanoids 2007; seed Section VI).

1. Approach rays: a grid (spacing ``grid_spacing_m``) on each face of the object's axis-aligned bounding box
   (object mesh frame) enlarged by ``box_padding_m`` per side, cast inward, perpendicular to the face
   (OpenRAVE ``grasping.py: computeBoxApproachRays``, defaults delta = 0.02 m, extents + 0.01 m,
   normalanglerange = 0). Each first hit gives a surface point and its outward face normal.
2. For each hit, roll angle and preshape, the hand's +Z (approach) is the inward normal and the roll turns the hand
   about it. Standoffs are positive (the seed's Section VI: "positive values for the distance between the palm and
   the object ... to avoid unwanted collision at the pre-grasp stage"; OpenRAVE's default list is (0, 0.025) m).
   ``standoff_mode="palm"`` (default, the seed's wording): the palm surface (:func:`palm_offset_m`) sits
   ``standoff`` back from the hit point along the approach, and the open fingers straddle whatever fits between them. ``"first-contact"``
   (OpenRAVE grasper's move-until-contact): the open hand starts outside the padded box, moves along the approach
   until it first touches the object or the table (coarse steps, then bisection) and backs off by the standoff —
   with the Barrett's converging fingertips this leaves the object in front of the tips, so closing rarely touches.
   ``"mixed"`` (default): all palm-mode pre-grasps first (in random order); if there are fewer than requested —
   the Barrett's open fingertips converge to ~12 mm apart, so on the 8 cm mug only thin parts fit between them —
   the rest are first-contact pre-grasps, so a job always gets the candidate count it asked for.
3. Candidates whose open hand collides with the object or the table at the pre-grasp, or whose hand origin lies
   below the table top, are dropped. A seeded random subset of the requested size is kept: the pool is shuffled
   with the generator and walked until enough valid candidates are found (same distribution as subsetting all
   valid ones, without testing the whole pool).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .errors import InvalidSettings
from .grasp import Grasp

#: OpenRAVE ``generate(rolls=arange(0, 2π, π/2))``: four rolls about the approach axis.
OPENRAVE_ROLLS_RAD: tuple[float, ...] = (0.0, math.pi / 2, math.pi, 3 * math.pi / 2)



@dataclass(frozen=True)
class SamplerSettings:
    """Every knob of the candidate sampler (metres, radians).

    ``grid_spacing_m`` 0.02 and ``box_padding_m`` 0.01: OpenRAVE ``computeBoxApproachRays`` (delta, extents + 0.01).
    ``standoffs_m`` (0.01, 0.025): OpenRAVE's (0, 0.025) without the zero (seed Section VI wants a positive palm
    distance). ``rolls_rad``: OpenRAVE's four rolls. ``preshapes``: None → the hand's ``default_preshapes`` (Barrett:
    OpenRAVE's Barrett–mug preshapes; parallel jaw: fully open), or its default joints. ``approach_step_m`` / ``approach_fine_iterations``: the move-until-contact search.
    ``faces``: which bounding-box faces cast rays (``+x -x +y -y +z -z``). ``standoff_mode``: ``"palm"`` or
    ``"first-contact"`` or ``"mixed"`` (module docstring).
    """

    grid_spacing_m: float = 0.02
    box_padding_m: float = 0.01
    standoffs_m: tuple[float, ...] = (0.01, 0.025)
    rolls_rad: tuple[float, ...] = OPENRAVE_ROLLS_RAD
    preshapes: tuple[dict[str, float], ...] | None = None
    approach_step_m: float = 0.01
    approach_fine_iterations: int = 8
    faces: tuple[str, ...] = ("+x", "-x", "+y", "-y", "+z", "-z")
    standoff_mode: str = "mixed"

    def __post_init__(self) -> None:
        if self.standoff_mode not in ("palm", "first-contact", "mixed"):
            raise InvalidSettings(f"standoff_mode must be 'palm', 'first-contact' or 'mixed', got {self.standoff_mode!r}")
        if not self.grid_spacing_m > 0 or self.box_padding_m < 0 or not self.approach_step_m > 0:
            raise InvalidSettings("grid_spacing_m and approach_step_m must be > 0 and box_padding_m >= 0")
        if not self.standoffs_m or any(s <= 0 for s in self.standoffs_m):
            raise InvalidSettings("standoffs_m must be a non-empty list of positive distances (m)")
        if not self.rolls_rad:
            raise InvalidSettings("rolls_rad must not be empty")
        bad = set(self.faces) - {"+x", "-x", "+y", "-y", "+z", "-z"}
        if bad or not self.faces:
            raise InvalidSettings(f"faces must be among +x -x +y -y +z -z, got {sorted(bad)}")

    def preshapes_for(self, hand) -> tuple[dict[str, float], ...]:
        if self.preshapes is not None:
            return tuple(dict(p) for p in self.preshapes)
        return tuple(dict(p) for p in hand.default_preshapes) or (hand.default_joints(),)


@dataclass(frozen=True)
class ApproachRay:
    """A surface hit: ``point`` (m) and outward ``normal`` in the object mesh frame, and the box face it came from."""

    point: np.ndarray
    normal: np.ndarray
    face: str


@dataclass(frozen=True)
class Candidate:
    """A sampled pre-grasp with where it came from."""

    grasp: Grasp
    face: str
    roll_rad: float
    standoff_m: float
    preshape: dict[str, float]
    ray_index: int
    standoff_mode: str = "palm"


def approach_rays(mesh, settings: SamplerSettings = SamplerSettings()) -> list[ApproachRay]:
    """Cast the grid rays of every selected face of the padded bounding box inward; keep the first hits."""
    lo, hi = mesh.bounds
    centre = 0.5 * (lo + hi)
    e = 0.5 * (hi - lo) + settings.box_padding_m
    d = settings.grid_spacing_m
    origins, dirs, faces = [], [], []
    for face in settings.faces:
        axis = "xyz".index(face[1])
        sign = 1.0 if face[0] == "+" else -1.0
        u_axis, v_axis = [a for a in range(3) if a != axis]

        def grid(ex: float) -> np.ndarray:   # OpenRAVE: r_[arange(-ex, -0.25δ, δ), 0, arange(δ, ex, δ)]
            return np.r_[np.arange(-ex, -0.25 * d, d), 0.0, np.arange(d, ex, d)]

        U, V = np.meshgrid(grid(e[u_axis]), grid(e[v_axis]))
        o = np.tile(centre, (U.size, 1))
        o[:, axis] += sign * e[axis]
        o[:, u_axis] += U.ravel()
        o[:, v_axis] += V.ravel()
        direction = np.zeros(3)
        direction[axis] = -sign
        origins.append(o)
        dirs.append(np.tile(direction, (U.size, 1)))
        faces += [face] * U.size
    O, D = np.concatenate(origins), np.concatenate(dirs)
    locations, index_ray, index_tri = mesh.ray.intersects_location(O, D, multiple_hits=False)
    rays = []
    for loc, ri, ti in sorted(zip(locations, index_ray, index_tri), key=lambda t: t[1]):
        n = np.asarray(mesh.face_normals[ti], float)
        if n @ D[ri] > 0:       # make the normal point back along the ray (out of the object), as OpenRAVE does
            n = -n
        rays.append(ApproachRay(point=np.asarray(loc, float), normal=n, face=faces[ri]))
    return rays


def hand_rotation(approach: np.ndarray, roll_rad: float) -> np.ndarray:
    """3×3 rotation whose +Z is the unit ``approach`` and whose X is a fixed perpendicular turned by ``roll_rad``."""
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x0 = np.cross(helper, z)
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(z, x0)
    x = math.cos(roll_rad) * x0 + math.sin(roll_rad) * y0
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def palm_offset_m(hand) -> float:
    """Height (m, along hand +Z) of the palm surface: the top of the root link's geometry (0 for the Barrett,
    whose hand frame is on the palm surface; the finger-joint plane for a parallel gripper whose frame is its base)."""
    return float(hand.palm_z_m)


def _pose(R: np.ndarray, point: np.ndarray, back_m: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = point - back_m * R[:, 2]
    return T


def _contact_distance(scene, R: np.ndarray, ray: ApproachRay, preshape: dict, start_m: float,
                      settings: SamplerSettings) -> float | None:
    """How far back from the hit point (m, along −approach) the open hand first touches; None if it starts in
    collision or never touches."""
    scene.set_hand(_pose(R, ray.point, start_m), preshape)
    if scene.in_collision():
        return None
    free, h = start_m, start_m
    floor = -settings.approach_step_m
    while True:
        h = free - settings.approach_step_m
        if h < floor:
            return None
        scene.set_hand(_pose(R, ray.point, h), preshape)
        if scene.in_collision():
            break
        free = h
    hit = h
    for _ in range(settings.approach_fine_iterations):
        mid = 0.5 * (free + hit)
        scene.set_hand(_pose(R, ray.point, mid), preshape)
        if scene.in_collision():
            hit = mid
        else:
            free = mid
    return free


def sample_candidate_pool(obj, hand, n: int | None, rng: np.random.Generator,
                          settings: SamplerSettings = SamplerSettings(), scene=None) -> list[Candidate]:
    """Up to ``n`` valid candidates (all of them if ``n`` is None) in the generator's random order.

    ``scene`` is a :class:`sim.engine.KinematicScene` for ``obj`` and ``hand`` (built if None). In ``"mixed"`` mode
    the palm-mode candidates come first, then (when short of ``n``) first-contact ones.
    """
    if n is not None and n < 0:
        raise InvalidSettings(f"number of candidates must be >= 0, got {n}")
    if scene is None:
        from .engine import KinematicScene

        scene = KinematicScene(obj, hand)
    if settings.standoff_mode != "mixed":
        return _pool(obj, hand, n, rng, settings, scene)
    out = _pool(obj, hand, n, rng, dataclasses.replace(settings, standoff_mode="palm"), scene)
    if n is None or len(out) < n:
        out += _pool(obj, hand, None if n is None else n - len(out), rng,
                     dataclasses.replace(settings, standoff_mode="first-contact"), scene)
    return out


def _pool(obj, hand, n: int | None, rng: np.random.Generator, settings: SamplerSettings, scene) -> list[Candidate]:
    preshapes = [hand.resolve_joints(p) for p in settings.preshapes_for(hand)]
    rays = approach_rays(obj.mesh, settings)
    half_diag = 0.5 * float(np.linalg.norm(obj.mesh.bounds[1] - obj.mesh.bounds[0])) + settings.box_padding_m
    start_m = 2 * half_diag + hand.approach_depth_m + settings.approach_step_m
    T_world_obj = np.asarray(obj.T_world_obj, float)
    palm_z = palm_offset_m(hand)
    shape = (len(rays), len(settings.rolls_rad), len(preshapes), len(settings.standoffs_m))
    order = rng.permutation(int(np.prod(shape))) if rays else np.array([], dtype=int)
    contact_cache: dict[tuple[int, int, int], float | None] = {}
    out: list[Candidate] = []
    for flat in order:
        if n is not None and len(out) >= n:
            break
        ri, oi, pi, si = np.unravel_index(int(flat), shape)
        ray, roll, pre, standoff = rays[ri], settings.rolls_rad[oi], preshapes[pi], settings.standoffs_m[si]
        R = hand_rotation(-ray.normal, roll)
        if settings.standoff_mode == "palm":
            h = palm_z
        else:
            key = (int(ri), int(oi), int(pi))
            if key not in contact_cache:
                contact_cache[key] = _contact_distance(scene, R, ray, pre, start_m, settings)
            h = contact_cache[key]
            if h is None:
                continue
        T = _pose(R, ray.point, h + standoff)
        if (T_world_obj @ T)[2, 3] < 0.0:          # hand origin below the table top
            continue
        scene.set_hand(T, pre)
        if scene.in_collision():
            continue
        out.append(Candidate(Grasp(T, pre), ray.face, float(roll), float(standoff), dict(pre), int(ri),
                             settings.standoff_mode))
    return out


def sample_candidates(obj, hand, n: int, rng: np.random.Generator, settings: SamplerSettings = SamplerSettings(),
                      scene=None) -> list[Grasp]:
    """``n`` collision-free pre-grasps (fewer if the pool has fewer valid ones), deterministic for a given ``rng``."""
    return [c.grasp for c in sample_candidate_pool(obj, hand, n, rng, settings, scene)]
