"""Grasp candidates by OpenRAVE's geometric sampler (Berenson et al., Humanoids 2007; seed Section VI).

1. Approach rays: a grid (spacing ``grid_spacing_m``) on each face of the object's axis-aligned bounding box
   (object mesh frame) enlarged by ``box_padding_m`` per side, cast inward, perpendicular to the face
   (OpenRAVE ``grasping.py: computeBoxApproachRays``, defaults delta = 0.02 m, extents + 0.01 m,
   normalanglerange = 0). Each first hit gives a surface point and its outward face normal.
2. For each hit, roll angle and preshape, the hand's +Z (approach) is the inward normal and the roll turns the hand
   about it. Standoffs are positive (the seed's Section VI: "positive values for the distance between the palm and
   the object ... to avoid unwanted collision at the pre-grasp stage"; OpenRAVE's default list is (0, 0.025) m).
   ``standoff_mode="palm"`` (the seed's wording): the palm surface (:func:`palm_offset_m`) sits ``standoff`` back
   from the hit point along the approach, and the open fingers straddle whatever fits between them. ``"first-contact"``
   (OpenRAVE grasper's move-until-contact): the open hand starts outside the padded box, moves along the approach
   until it first touches the object or the table (coarse steps, then bisection) and backs off by the standoff.
   ``"mixed"`` (default): all palm-mode pre-grasps first (in random order); if there are fewer than requested,
   palm-mode pre-grasps on ``topup_surface_rays`` seeded surface rays (OpenRAVE's optional surface samples along
   −normal), then first-contact pre-grasps on the box rays, so a job gets the candidate count it asked for whenever
   the object allows it.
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

#: OpenRAVE ``test_grasping``'s Barrett–mug preshapes, the Barrett sampler's defaults before the measured spread-0 set
#: of the hand file (docs/prefilter.md): pass them as ``SamplerSettings.preshapes`` for OpenRAVE's set.
OPENRAVE_BARRETT_MUG_PRESHAPES: tuple[dict[str, float], ...] = (
    {"f1": 0.5, "f2": 0.5, "f3": 0.5, "spread": math.pi / 3},
    {"f1": 0.5, "f2": 0.5, "f3": 0.5, "spread": 0.0},
    {"f1": 0.0, "f2": 0.0, "f3": 0.0, "spread": math.pi / 2},
)


@dataclass(frozen=True)
class SamplerSettings:
    """Every knob of the candidate sampler (metres, radians).

    ``grid_spacing_m`` 0.02 and ``box_padding_m`` 0.01: OpenRAVE ``computeBoxApproachRays`` (delta, extents + 0.01).
    ``standoffs_m`` (0.01, 0.025): OpenRAVE's (0, 0.025) without the zero (seed Section VI wants a positive palm
    distance). ``rolls_rad``: OpenRAVE's four rolls. ``preshapes``: None → the hand's ``default_preshapes`` (Barrett:
    spread 0 with the fingers at 0.5, 0.8 and 0 rad, measured in docs/prefilter.md; parallel jaw: fully open), or
    its default joints. ``approach_step_m`` / ``approach_fine_iterations``: the move-until-contact search.
    ``faces``: which bounding-box faces cast rays (``+x -x +y -y +z -z``). ``standoff_mode``: ``"palm"`` or
    ``"first-contact"`` or ``"mixed"`` (module docstring). ``topup_surface_rays``: the surface rays ``"mixed"`` tries
    in palm mode when the box rays fall short (0: straight to first-contact).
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
    method: str = "auto"  # "openrave" | "antipodal" | "auto" (antipodal for parallel jaws)
    surface_rays: int = 0  # OpenRAVE's optional rays from seeded surface samples along −normal
    topup_surface_rays: int = 1000  # "mixed": palm-mode surface rays tried before first-contact when short
    dedup_position_m: float = 0.005  # near-duplicates (hand origins this close and ...
    dedup_angle_rad: float = math.radians(10.0)  # ... orientations this close, same preshape) are merged
    antipodal_mu: float | None = None  # friction cone of the antipodal sampler (None: the object's μ_hand)
    antipodal_approaches: int = 8  # approach directions sampled about each antipodal grasp axis
    antipodal_max_points: int = 20000  # surface points tried before the antipodal sampler gives up

    def __post_init__(self) -> None:
        if self.method not in ("auto", "openrave", "antipodal"):
            raise InvalidSettings(f"method must be 'auto', 'openrave' or 'antipodal', got {self.method!r}")
        if (
            self.surface_rays < 0
            or self.topup_surface_rays < 0
            or self.antipodal_approaches < 1
            or self.antipodal_max_points < 1
        ):
            raise InvalidSettings(
                "surface_rays and topup_surface_rays must be >= 0, antipodal_approaches and antipodal_max_points >= 1"
            )
        if self.dedup_position_m < 0 or self.dedup_angle_rad < 0:
            raise InvalidSettings("dedup_position_m and dedup_angle_rad must be >= 0")
        if self.antipodal_mu is not None and not self.antipodal_mu > 0:
            raise InvalidSettings("antipodal_mu must be > 0")
        if self.standoff_mode not in ("palm", "first-contact", "mixed"):
            raise InvalidSettings(
                f"standoff_mode must be 'palm', 'first-contact' or 'mixed', got {self.standoff_mode!r}"
            )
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
    """A sampled pre-grasp with where it came from (object mesh frame, m, rad).

    ``sampler`` is ``"openrave"`` (box or surface rays) or ``"antipodal"``; ``face`` the bounding-box face of the ray
    (``"surface"`` for surface-sampled rays, ``"antipodal"``); ``point`` the ray's surface hit or the antipodal
    first contact; ``approach`` the hand's +Z; ``contact2`` / ``width_m`` the antipodal second contact and the
    distance between the two contacts.
    """

    grasp: Grasp
    face: str
    roll_rad: float
    standoff_m: float
    preshape: dict[str, float]
    ray_index: int
    standoff_mode: str = "palm"
    sampler: str = "openrave"
    point: np.ndarray | None = None
    contact2: np.ndarray | None = None
    width_m: float | None = None

    @property
    def approach(self) -> np.ndarray:
        return np.asarray(self.grasp.pose, float)[:3, 2]

    def provenance(self) -> dict:
        """JSON-ready record of how the candidate was made (stored with it and returned by the API / CSV)."""
        out = {
            "sampler": self.sampler,
            "face": self.face,
            "ray_index": int(self.ray_index),
            "approach": [float(v) for v in self.approach],
            "roll_rad": float(self.roll_rad),
            "standoff_m": float(self.standoff_m),
            "standoff_mode": self.standoff_mode,
            "preshape": {k: float(v) for k, v in self.preshape.items()},
            "point": None if self.point is None else [float(v) for v in self.point],
        }
        if self.sampler == "antipodal" and self.contact2 is not None and self.width_m is not None:
            out["contact2"] = [float(v) for v in self.contact2]
            out["width_m"] = float(self.width_m)
        return out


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

        def grid(ex: float) -> np.ndarray:  # OpenRAVE: r_[arange(-ex, -0.25δ, δ), 0, arange(δ, ex, δ)]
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
    starts, dirs_all = np.concatenate(origins), np.concatenate(dirs)
    locations, index_ray, index_tri = mesh.ray.intersects_location(starts, dirs_all, multiple_hits=False)
    rays = []
    for loc, ri, ti in sorted(zip(locations, index_ray, index_tri), key=lambda t: t[1]):
        n = np.asarray(mesh.face_normals[ti], float)
        if n @ dirs_all[ri] > 0:  # make the normal point back along the ray (out of the object), as OpenRAVE does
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


def _contact_distance(
    scene, R: np.ndarray, ray: ApproachRay, preshape: dict, start_m: float, settings: SamplerSettings
) -> float | None:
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


def sampler_method(hand, settings: SamplerSettings) -> str:
    """The sampler a job uses: the setting, or for ``"auto"`` antipodal for parallel jaws, OpenRAVE's otherwise."""
    if settings.method != "auto":
        return settings.method
    return "antipodal" if hand.is_parallel_jaw else "openrave"


def sample_candidate_pool(
    obj,
    hand,
    n: int | None,
    rng: np.random.Generator,
    settings: SamplerSettings = SamplerSettings(),
    scene=None,
    summary: dict | None = None,
) -> list[Candidate]:
    """Up to ``n`` valid, distinct candidates (all of them if ``n`` is None) in the generator's random order.

    ``scene`` is a :class:`sim.engine.KinematicScene` for ``obj`` and ``hand`` (built if None). OpenRAVE's sampler in
    ``"mixed"`` mode: the palm-mode candidates come first, then (when short of ``n``) first-contact ones. Near-
    duplicates (:attr:`SamplerSettings.dedup_position_m` / ``dedup_angle_rad``, same preshape) are merged; a
    ``summary`` dict, if given, receives the counts (method, returned, merged, distinct approach directions).
    """
    if n is not None and n < 0:
        raise InvalidSettings(f"number of candidates must be >= 0, got {n}")
    if scene is None:
        from .engine import KinematicScene

        scene = KinematicScene(obj, hand)
    method = sampler_method(hand, settings)
    kept = _Distinct(settings)
    if method == "antipodal":
        if n is None:
            raise InvalidSettings("the antipodal sampler needs a candidate count")
        out = antipodal_candidates(obj, hand, n, rng, settings, scene, kept)
    elif settings.standoff_mode != "mixed":
        out = _pool(obj, hand, n, rng, settings, scene, kept)
    else:
        palm = dataclasses.replace(settings, standoff_mode="palm")
        out = _pool(obj, hand, n, rng, palm, scene, kept)
        if settings.topup_surface_rays and (n is None or len(out) < n):
            rays = _surface_rays(obj.mesh, settings.topup_surface_rays, rng)
            out += _pool(obj, hand, None if n is None else n - len(out), rng, palm, scene, kept, rays)
        if n is None or len(out) < n:
            out += _pool(
                obj,
                hand,
                None if n is None else n - len(out),
                rng,
                dataclasses.replace(settings, standoff_mode="first-contact"),
                scene,
                kept,
            )
    if summary is not None:
        summary.update(
            {
                "method": method,
                "requested": n,
                "returned": len(out),
                "merged_duplicates": kept.merged,
                "approach_directions": distinct_directions([c.approach for c in out]),
            }
        )
    return out


def distinct_directions(vectors, min_angle_rad: float = math.radians(30.0)) -> int:
    """How many approach directions differ by more than ``min_angle_rad`` (greedy clustering in the given order)."""
    reps: list[np.ndarray] = []
    cos = math.cos(min_angle_rad)
    for v in vectors:
        v = np.asarray(v, float) / np.linalg.norm(v)
        if all(float(v @ r) < cos for r in reps):
            reps.append(v)
    return len(reps)


class _Distinct:
    """The kept candidates' poses, to merge near-duplicates (hand origins within ``dedup_position_m`` and
    orientations within ``dedup_angle_rad``, same preshape) before anything is simulated."""

    def __init__(self, settings: SamplerSettings) -> None:
        self.pos_m, self.angle = settings.dedup_position_m, settings.dedup_angle_rad
        self.poses: list[tuple[np.ndarray, np.ndarray, tuple]] = []
        self.merged = 0

    def add(self, T: np.ndarray, preshape: dict[str, float]) -> bool:
        """Keep ``T`` unless a kept pose is within the thresholds (then count it as merged and return False)."""
        key = tuple(sorted((k, round(float(v), 6)) for k, v in preshape.items()))
        cos_half = math.cos(self.angle / 2.0)
        for p, R, k in self.poses:
            if k == key and np.linalg.norm(T[:3, 3] - p) <= self.pos_m:
                # rotation angle θ between R and T's: trace = 1 + 2 cos θ; within ⇔ cos(θ/2) ≥ cos(angle/2)
                c = math.sqrt(max(0.0, 1.0 + float(np.trace(R.T @ T[:3, :3])))) / 2.0
                if c >= cos_half:
                    self.merged += 1
                    return False
        self.poses.append((T[:3, 3].copy(), T[:3, :3].copy(), key))
        return True


def _surface_rays(mesh, k: int, rng: np.random.Generator) -> list[ApproachRay]:
    """OpenRAVE's surface-sampled approach rays: ``k`` seeded, area-weighted surface points with their outward
    normals (the hand approaches along −normal)."""
    if k <= 0:
        return []
    import trimesh

    pts, faces = trimesh.sample.sample_surface(mesh, k, seed=int(rng.integers(2**31)))
    return [
        ApproachRay(point=np.asarray(p, float), normal=np.asarray(mesh.face_normals[f], float), face="surface")
        for p, f in zip(pts, faces)
    ]


def _pool(
    obj,
    hand,
    n: int | None,
    rng: np.random.Generator,
    settings: SamplerSettings,
    scene,
    kept: _Distinct,
    rays: list[ApproachRay] | None = None,
) -> list[Candidate]:
    """Up to ``n`` valid, distinct candidates on ``rays`` (default: the box rays and ``settings.surface_rays``
    surface rays) × rolls × preshapes × standoffs, walked in the generator's random order."""
    preshapes = [hand.resolve_joints(p) for p in settings.preshapes_for(hand)]
    if rays is None:
        rays = approach_rays(obj.mesh, settings) + _surface_rays(obj.mesh, settings.surface_rays, rng)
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
            hit = contact_cache[key]
            if hit is None:
                continue
            h = hit
        T = _pose(R, ray.point, h + standoff)
        if (T_world_obj @ T)[2, 3] < 0.0:  # hand origin below the table top
            continue
        scene.set_hand(T, pre)
        if scene.in_collision():
            continue
        if not kept.add(T, pre):
            continue
        out.append(
            Candidate(
                Grasp(T, pre),
                ray.face,
                float(roll),
                float(standoff),
                dict(pre),
                int(ri),
                settings.standoff_mode,
                point=ray.point,
            )
        )
    return out


def _cone_direction(axis: np.ndarray, half_angle: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector uniformly distributed over the spherical cap of ``half_angle`` (rad) about unit ``axis``."""
    cos_t = 1.0 - rng.random() * (1.0 - math.cos(half_angle))
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * math.pi * rng.random()
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    return cos_t * axis + sin_t * (math.cos(phi) * u + math.sin(phi) * v)


def antipodal_candidates(
    obj, hand, n: int, rng: np.random.Generator, settings: SamplerSettings, scene, kept: _Distinct | None = None
) -> list[Candidate]:
    """Parallel-jaw candidates by the antipodal recipe (Dex-Net 2.0, Mahler et al. 2017; ACRONYM, Eppner et al.
    2021), object mesh frame, SI units.

    For a seeded surface point p1 with outward normal n1, a grasp axis a is drawn uniformly inside the friction
    cone about −n1 (half-angle atan μ); a ray from p1 along a finds the second contact p2 (where it leaves the
    object) with outward normal n2; the pair is kept if the width |p2 − p1| fits the stroke (with 2 mm to spare)
    and a lies inside the friction cone about n2 too. The hand's X (closing axis) is a, its +Z (approach) one of
    ``antipodal_approaches`` directions about a (seeded start angle), and the grasp centre between the fingertips
    (:attr:`HandSpec.tcp_z_m`) sits at (p1 + p2)/2 with the jaw fully open; poses colliding with the object or the
    table are dropped.
    """
    import trimesh

    mesh = obj.mesh
    mu = settings.antipodal_mu if settings.antipodal_mu is not None else float(obj.mu_hand)
    half = math.atan(mu)
    cos_half = math.cos(half)
    ((dof_name, dof),) = hand.preshape_dofs.items()
    stroke = dof.upper
    open_pre = hand.resolve_joints({dof_name: stroke})
    T_world_obj = np.asarray(obj.T_world_obj, float)
    kept = kept if kept is not None else _Distinct(settings)
    out: list[Candidate] = []
    tried = 0
    batch = max(64, 4 * n)
    while len(out) < n and tried < settings.antipodal_max_points:
        pts, faces = trimesh.sample.sample_surface(mesh, batch, seed=int(rng.integers(2**31)))
        for p1, f1 in zip(pts, faces):
            tried += 1
            if len(out) >= n or tried > settings.antipodal_max_points:
                break
            n1 = np.asarray(mesh.face_normals[f1], float)
            a = _cone_direction(-n1, half, rng)
            start = p1 + 1e-5 * a
            locs, _, tris = mesh.ray.intersects_location([start], [a], multiple_hits=True)
            if len(locs) == 0:
                continue
            d = (locs - start) @ a
            k = int(np.argmin(np.where(d > 1e-6, d, np.inf)))
            if not d[k] > 1e-6:
                continue
            p2, n2 = np.asarray(locs[k], float), np.asarray(mesh.face_normals[tris[k]], float)
            width = float(np.linalg.norm(p2 - p1))
            if width > stroke - 0.002 or float(n2 @ a) < cos_half:
                continue
            centre = 0.5 * (p1 + p2)
            x = (p2 - p1) / width
            helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
            u0 = np.cross(x, helper)
            u0 /= np.linalg.norm(u0)
            v0 = np.cross(x, u0)
            phi0 = 2.0 * math.pi * rng.random()
            for j in range(settings.antipodal_approaches):
                phi = phi0 + 2.0 * math.pi * j / settings.antipodal_approaches
                z = math.cos(phi) * u0 + math.sin(phi) * v0
                T = np.eye(4)
                T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
                T[:3, 3] = centre - hand.tcp_z_m * z
                if (T_world_obj @ T)[2, 3] < 0.0:
                    continue
                scene.set_hand(T, open_pre)
                if scene.in_collision() or not kept.add(T, open_pre):
                    continue
                out.append(
                    Candidate(
                        Grasp(T, dict(open_pre)),
                        "antipodal",
                        float(phi % (2 * math.pi)),
                        0.0,
                        dict(open_pre),
                        -1,
                        "antipodal",
                        sampler="antipodal",
                        point=np.asarray(p1, float),
                        contact2=p2,
                        width_m=width,
                    )
                )
                if len(out) >= n:
                    break
    return out


def sample_candidates(
    obj, hand, n: int, rng: np.random.Generator, settings: SamplerSettings = SamplerSettings(), scene=None
) -> list[Grasp]:
    """``n`` collision-free pre-grasps (fewer if the pool has fewer valid ones), deterministic for a given ``rng``."""
    return [c.grasp for c in sample_candidate_pool(obj, hand, n, rng, settings, scene)]
