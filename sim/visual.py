"""Pictures of a grasp: a trimesh ``Scene`` / GLB of the object with the hand posed at the pre-grasp and at the final
simulated configuration, and a headless PNG thumbnail (matplotlib mplot3d, Agg backend — no GL needed).

Frames: meshes come in the object mesh frame (``obj``, metres); the scene is built in the world frame (table top at
z = 0, +Z up) by applying ``T_world_obj`` so pictures show the object as it rests on the table. The hand is drawn
with its visual meshes decimated to a face budget per link (:mod:`sim.visual_meshes`; collision geometry for links
without visual meshes), posed in the object mesh frame by :meth:`sim.engine.KinematicScene.link_poses`.

Only :func:`hand_link_meshes` / :func:`grasp_artefacts` touch the engine (imported lazily), so the renderers work in
a process without dartpy.
"""

from __future__ import annotations

import io
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import trimesh

from .visual_meshes import link_drawing_meshes, posed_link_meshes

if TYPE_CHECKING:  # pragma: no cover
    from .grasp import Grasp
    from .objects import ObjectModel

# RGBA in 0–255. Object neutral grey, final hand steel blue (opaque), pre-grasp hand green and translucent.
OBJECT_RGBA = (200, 170, 120, 255)
FINAL_HAND_RGBA = (70, 110, 180, 255)
PREGRASP_HAND_RGBA = (60, 180, 90, 110)
TABLE_RGBA = (150, 150, 150, 90)

# Thumbnail rendering: at most this many triangles per mesh are drawn (mplot3d draws polygons one by one).
MAX_THUMBNAIL_FACES = 6000

LinkMeshes = list[tuple[str, trimesh.Trimesh]]
#: What a drawing shows of the hand: ``"drawing"`` its decimated visual meshes (collision geometry where a link has
#: none, :func:`sim.visual_meshes.link_drawing_meshes`), ``"collision"`` the collision geometry the physics uses.
HandGeometry = Literal["drawing", "collision"]


def _material_visual(mesh: trimesh.Trimesh, rgba: tuple[int, int, int, int]) -> trimesh.Trimesh:
    """A copy of ``mesh`` carrying a glTF PBR material with a flat base colour (alpha blended if translucent)."""
    out = mesh.copy()
    mat = trimesh.visual.material.PBRMaterial(
        baseColorFactor=[c / 255.0 for c in rgba],
        metallicFactor=0.1,
        roughnessFactor=0.8,
        alphaMode="BLEND" if rgba[3] < 255 else "OPAQUE",
        doubleSided=True,
    )
    out.visual = trimesh.visual.TextureVisuals(material=mat)
    out.metadata["rgba"] = tuple(rgba)
    return out


def table_mesh(object_mesh: trimesh.Trimesh, T_world_obj: np.ndarray, thickness_m: float = 0.004) -> trimesh.Trimesh:
    """A thin slab under the resting object (world frame, top face at z = 0), 1.6× the object's footprint."""
    world_bounds = trimesh.transform_points(trimesh.bounds.corners(object_mesh.bounds), T_world_obj)
    lo, hi = world_bounds.min(axis=0), world_bounds.max(axis=0)
    size = max(float(np.max(hi[:2] - lo[:2])), 0.05) * 1.6
    slab = trimesh.creation.box(extents=(size, size, thickness_m))
    centre = (lo[:2] + hi[:2]) / 2
    slab.apply_translation([centre[0], centre[1], -thickness_m / 2])
    return slab


def grasp_scene(
    object_mesh: trimesh.Trimesh,
    pregrasp_links: LinkMeshes | None = None,
    final_links: LinkMeshes | None = None,
    *,
    T_world_obj: np.ndarray | None = None,
    with_table: bool = True,
) -> trimesh.Scene:
    """The object, the hand at the pre-grasp (translucent green) and at the final configuration (blue).

    Node names: ``object``, ``table``, ``pregrasp__<link>``, ``final__<link>`` — the browser viewer toggles the two
    hand groups by these prefixes. All geometry in the world frame, metres.
    """
    T = np.eye(4) if T_world_obj is None else np.asarray(T_world_obj, float)
    scene = trimesh.Scene()

    def add(mesh: trimesh.Trimesh, rgba, node: str, already_world: bool = False) -> None:
        m = _material_visual(mesh, rgba)
        if not already_world:
            m.apply_transform(T)
        scene.add_geometry(m, node_name=node, geom_name=node)

    add(object_mesh, OBJECT_RGBA, "object")
    if with_table:
        add(table_mesh(object_mesh, T), TABLE_RGBA, "table", already_world=True)
    for prefix, links, rgba in (
        ("pregrasp", pregrasp_links, PREGRASP_HAND_RGBA),
        ("final", final_links, FINAL_HAND_RGBA),
    ):
        for name, mesh in links or []:
            if mesh is None or len(mesh.faces) == 0:
                continue
            add(mesh, rgba, f"{prefix}__{name}")
    return scene


def scene_to_glb(scene: trimesh.Scene) -> bytes:
    """The scene as binary glTF 2.0 (what the dashboard's three.js viewer loads)."""
    return scene.export(file_type="glb")


def _scene_meshes(scene: trimesh.Scene) -> Iterable[tuple[str, trimesh.Trimesh]]:
    for node in scene.graph.nodes_geometry:
        T, geom_name = scene.graph[node]
        geom = scene.geometry[geom_name]
        if isinstance(geom, trimesh.Trimesh):
            m = geom.copy()
            m.apply_transform(T)
            m.metadata["rgba"] = geom.metadata.get("rgba", (180, 180, 180, 255))
            yield node, m


def render_thumbnail(
    scene: trimesh.Scene, *, size_px: int = 200, elev_deg: float = 25.0, azim_deg: float = -60.0
) -> bytes:
    """A PNG (``size_px`` square) of the scene with Lambert shading from a fixed light; headless (Agg).

    The view is a perspective of the world frame with +Z up; axes are hidden and scaled equally so the hand
    and object keep their true proportions.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    dpi = 100
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax: Any = fig.add_axes((0, 0, 1, 1), projection="3d")  # an Axes3D (mpl_toolkits has no type information)
    light = np.array([0.4, -0.5, 0.77])
    light /= np.linalg.norm(light)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for node, mesh in _scene_meshes(scene):
        if node == "table":
            continue
        keep = np.arange(len(mesh.faces))
        if len(keep) > MAX_THUMBNAIL_FACES:  # an even subsample: a thumbnail, not a measurement
            keep = np.linspace(0, len(mesh.faces) - 1, MAX_THUMBNAIL_FACES).astype(int)
        tris = mesh.vertices[mesh.faces[keep]]
        normals = mesh.face_normals[keep]
        shade = 0.35 + 0.65 * np.abs(normals @ light)
        rgba = np.asarray(mesh.metadata["rgba"], float) / 255.0
        colors = np.clip(rgba[None, :3] * shade[:, None], 0, 1)
        alpha = np.full((len(tris), 1), max(rgba[3], 0.25))
        ax.add_collection3d(
            Poly3DCollection(tris, facecolors=np.hstack([colors, alpha]), edgecolors="none", linewidths=0)
        )
        lo, hi = np.minimum(lo, mesh.bounds[0]), np.maximum(hi, mesh.bounds[1])
    if not np.all(np.isfinite(lo)):
        lo, hi = -np.ones(3) * 0.05, np.ones(3) * 0.05
    centre, half = (lo + hi) / 2, float(np.max(hi - lo)) / 2 or 0.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1), zoom=1.4)  # the equal-axes cube leaves wide margins at the default zoom
    ax.view_init(elev=elev_deg, azim=azim_deg)
    ax.set_axis_off()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white")
    return buf.getvalue()


def hand_link_meshes(
    obj: ObjectModel,
    hand,
    T_obj_hand: np.ndarray,
    joints: dict[str, float],
    scene=None,
    geometry: HandGeometry = "drawing",
) -> LinkMeshes:
    """The hand's link meshes at ``T_obj_hand`` (object mesh frame) and ``joints`` (preshape DOFs or the full
    joint vector), posed by the engine's kinematic scene. Pass ``scene`` to reuse one ``KinematicScene``;
    ``geometry`` says which meshes (:data:`HandGeometry`)."""
    if scene is None:
        from .engine import KinematicScene  # lazy: the only dartpy-backed import of this module

        scene = KinematicScene(obj, hand)
    scene.set_hand(np.asarray(T_obj_hand, float), dict(joints))
    if geometry == "collision":
        return [(name, mesh.copy()) for name, mesh in scene.link_meshes()]
    return posed_link_meshes(link_drawing_meshes(hand), scene.link_poses())


@dataclass(frozen=True)
class GraspArtefacts:
    """What the dashboard shows for one ranked grasp: the GLB scene and a PNG thumbnail (bytes)."""

    glb: bytes
    png: bytes


def grasp_artefacts(
    obj: ObjectModel,
    hand,
    grasp: Grasp,
    *,
    final_T_obj_hand: np.ndarray | None = None,
    final_joints: dict[str, float] | None = None,
    thumbnail_px: int = 200,
    kinematic_scene=None,
    hand_geometry: HandGeometry = "drawing",
) -> GraspArtefacts:
    """GLB + PNG of ``grasp`` on ``obj``: the pre-grasp and, if given, the final simulated configuration.

    ``final_T_obj_hand`` is the hand pose relative to the object after lift and hold (the inverse of the nominal
    trial's ``object_pose_in_hand_final``), ``final_joints`` its ``final_joints``. The hand is drawn with
    ``hand_geometry`` (:data:`HandGeometry`). Call from the worker (needs dartpy).
    """
    pre = hand_link_meshes(obj, hand, grasp.pose, grasp.joints, scene=kinematic_scene, geometry=hand_geometry)
    final = None
    if final_T_obj_hand is not None:
        final_q = final_joints or grasp.joints
        final = hand_link_meshes(obj, hand, final_T_obj_hand, final_q, scene=kinematic_scene, geometry=hand_geometry)
    scene = grasp_scene(obj.mesh, pre, final, T_world_obj=obj.T_world_obj)
    approach_world = np.asarray(obj.T_world_obj, float)[:3, :3] @ np.asarray(grasp.pose, float)[:3, 2]
    elev, azim = side_view(approach_world)
    return GraspArtefacts(
        glb=scene_to_glb(scene), png=render_thumbnail(scene, size_px=thumbnail_px, elev_deg=elev, azim_deg=azim)
    )


def side_view(approach_world: np.ndarray, elev_deg: float = 25.0) -> tuple[float, float]:
    """Camera (elevation, azimuth) in degrees that looks at a grasp from the side: the camera sits perpendicular
    to the hand's approach direction (world frame) and ``elev_deg`` above the table, so the gap between palm and
    object is visible. A vertical approach (top grasp) gets a fixed azimuth of −60°."""
    a = np.asarray(approach_world, float)
    horizontal = np.array([a[0], a[1]])
    if np.linalg.norm(horizontal) < 0.2 * max(float(np.linalg.norm(a)), 1e-12):
        return elev_deg, -60.0
    # Perpendicular in the table plane, turned a little toward the hand's side so the palm is not hidden.
    perp = np.array([-horizontal[1], horizontal[0]]) / np.linalg.norm(horizontal)
    toward_hand = -horizontal / np.linalg.norm(horizontal)
    d = perp + 0.5 * toward_hand
    return elev_deg, float(np.degrees(np.arctan2(d[1], d[0])))


def hand_scene(hand, q: dict[str, float], geometry: HandGeometry = "drawing") -> trimesh.Scene:
    """``hand`` alone at joint values ``q`` (hand frame as the world, +Z = approach), one node per link, drawn with
    ``geometry`` (:data:`HandGeometry`: its decimated visual meshes by default)."""
    scene = trimesh.Scene()
    if geometry == "collision":
        links = hand.link_meshes(q)
    else:
        links = posed_link_meshes(link_drawing_meshes(hand), hand.forward_kinematics(q))
    for name, mesh in links:
        scene.add_geometry(_material_visual(mesh, FINAL_HAND_RGBA), node_name=name, geom_name=name)
    return scene


def hand_png(
    hand, q: dict[str, float], *, geometry: HandGeometry = "drawing", size_px: int = 400, azim_deg: float = -60.0
) -> bytes:
    """A PNG of :func:`hand_scene` (+Z = approach pointing up). For checking a hand description by eye."""
    return render_thumbnail(hand_scene(hand, q, geometry), size_px=size_px, elev_deg=15.0, azim_deg=azim_deg)
