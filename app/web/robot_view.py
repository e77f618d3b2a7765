"""The arm in viser, drawn from the MJCF's geoms (Kinova's link meshes and primitives): one scene frame per
body, its geoms as child meshes.

Posing one frame per body is ~3× cheaper than one node per geom. Poses come from this view's own
`MjData` (forward kinematics of a snapshot q), so the render thread never reads the simulation's data
while the control thread writes it. The arm can be tinted toward red (the singular-region warning), and
the tool's last body is drawn a second time as a translucent "ghost" at another pose (the reference).
"""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh
import viser

TINT_LEVELS = 20  # the tint is quantised so colours are resent only when they visibly change
WARNING_RGB = np.array([0.9, 0.08, 0.05])
GHOST_RGB = np.array([0.35, 0.6, 1.0])
ARM_GROUP = 2  # the MJCF's visual group for the arm


def geom_mesh(model: mujoco.MjModel, geom: int) -> trimesh.Trimesh | None:
    """A mesh of geom `geom` in its own frame (a mesh geom's vertices as MuJoCo compiled them, about the
    mesh's centre, which `geom_pos`/`geom_quat` place), or None for unsupported types."""
    kind, size = model.geom_type[geom], model.geom_size[geom]
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[geom]
        v0, f0 = model.mesh_vertadr[mesh], model.mesh_faceadr[mesh]
        return trimesh.Trimesh(model.mesh_vert[v0: v0 + model.mesh_vertnum[mesh]],
                               model.mesh_face[f0: f0 + model.mesh_facenum[mesh]], process=False)  # fmt: skip
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[16, 12])
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size[:3])
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    return None


def coarsen(mesh: trimesh.Trimesh, digits: int = 2) -> trimesh.Trimesh:
    """`mesh` simplified by vertex clustering: vertices rounded to `digits` decimals of a metre (1 cm) merge, and
    the faces that collapse or flip over go (a flipped sliver shades as a dark speckle). Kinova's links keep
    their shape at about a quarter of the faces (42k → 11k)."""
    mesh = mesh.copy()
    normals = mesh.face_normals.copy()
    mesh.merge_vertices(digits_vertex=digits)
    corners = mesh.vertices[mesh.faces]
    area_normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    mesh.update_faces(np.einsum("ij,ij->i", area_normals, normals) > 0.0)
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    return mesh


def rgb255(rgb: np.ndarray) -> tuple[int, int, int]:
    """An RGB colour in [0, 1] as 0–255 integers (a handle's `color` setter sends values unconverted)."""
    r, g, b = (int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgb)
    return r, g, b


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """wxyz quaternion of a rotation matrix."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).reshape(9))
    return quat


def matrix_from_quat(wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit wxyz quaternion."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(wxyz, dtype=float))
    return R.reshape(3, 3)


class RobotView:
    """The arm's bodies in `scene` under `root`, posed by `update(q)`; `tool_site` is the task point."""

    def __init__(self, scene: viser.SceneApi, model: mujoco.MjModel, qpos_index: np.ndarray,
                 tool_site: str = "tool", root: str = "/robot", shadows: bool = True,
                 coarse: bool = False) -> None:  # fmt: skip
        """`shadows`: the arm casts shadows; `coarse`: its meshes are simplified (`coarsen`). Compare mode's four
        arms are coarse and cast none: in a browser without a GPU (software WebGL) the page's first clicks after
        loading four full-detail arms took 20–40 s."""
        self.model = model
        self.shadows, self.coarse = shadows, coarse
        self.data = mujoco.MjData(model)
        self.qpos_index = qpos_index
        self._frames: dict[int, viser.FrameHandle] = {}
        self._meshes: list[tuple[viser.MeshHandle, np.ndarray]] = []  # (handle, base rgb 0..1)
        self.body_meshes: dict[int, list[viser.MeshHandle]] = {}  # MuJoCo body id -> its meshes (not the ghost)
        self._tint_level = 0
        for body in range(1, model.nbody):
            geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_group[g] == ARM_GROUP]
            if not geoms:
                continue
            name = f"{root}/{model.body(body).name}"
            self._frames[body] = scene.add_frame(name, show_axes=False)
            for g in geoms:
                self._add_geom(scene, f"{name}/{model.geom(g).name or g}", g, model.geom_pos[g], model.geom_quat[g])
        site = model.site(tool_site)
        self.tool_body = int(model.site_bodyid[site.id])
        self._site_pos, self._site_quat = model.site_pos[site.id].copy(), model.site_quat[site.id].copy()
        self.ghost = self._add_ghost(scene, f"{root}_ghost")

    def _add_geom(self, scene: viser.SceneApi, name: str, geom: int, pos: np.ndarray, quat: np.ndarray,
                  opacity: float | None = None) -> viser.MeshHandle | None:  # fmt: skip
        mesh = geom_mesh(self.model, geom)
        if mesh is None:
            return None
        if self.coarse:
            mesh = coarsen(mesh)
        rgb = GHOST_RGB if opacity is not None else self.model.geom_rgba[geom, :3].astype(float)
        handle = scene.add_mesh_simple(name, mesh.vertices, mesh.faces, color=rgb255(rgb), opacity=opacity,
                                       position=pos, wxyz=quat,
                                       cast_shadow=self.shadows and opacity is None)  # fmt: skip
        if opacity is None:
            self._meshes.append((handle, rgb))
            self.body_meshes.setdefault(int(self.model.geom_bodyid[geom]), []).append(handle)
        return handle

    def _add_ghost(self, scene: viser.SceneApi, name: str) -> viser.FrameHandle:
        """The tool's body, translucent, in a frame placed at the tool point (pose it with `set_ghost`)."""
        ghost = scene.add_frame(name, show_axes=True, axes_length=0.08, axes_radius=0.004)
        # geom pose in the site frame = (site in body)⁻¹ · (geom in body)
        site_inv_quat = np.empty(4)
        mujoco.mju_negQuat(site_inv_quat, self._site_quat)
        for g in range(self.model.ngeom):
            if self.model.geom_bodyid[g] != self.tool_body or self.model.geom_group[g] != ARM_GROUP:
                continue
            pos, quat = np.empty(3), np.empty(4)
            mujoco.mju_rotVecQuat(pos, self.model.geom_pos[g] - self._site_pos, site_inv_quat)
            mujoco.mju_mulQuat(quat, site_inv_quat, self.model.geom_quat[g])
            self._add_geom(scene, f"{name}/{self.model.geom(g).name or g}", g, pos, quat, opacity=0.35)
        return ghost

    def update(self, q: np.ndarray) -> None:
        """Pose every body frame at joint positions q (the controller's joint order)."""
        self.data.qpos[self.qpos_index] = q
        mujoco.mj_kinematics(self.model, self.data)
        for body, frame in self._frames.items():
            frame.position = self.data.xpos[body]
            frame.wxyz = self.data.xquat[body]

    def set_visible(self, visible: bool) -> None:
        """Show or hide the arm and its ghost (compare mode hides the single arm)."""
        for frame in self._frames.values():
            frame.visible = visible
        self.ghost.visible = visible

    def set_ghost(self, R: np.ndarray, p: np.ndarray) -> None:
        """Place the translucent ghost's tool point at pose (R, p)."""
        self.ghost.position = p
        self.ghost.wxyz = quat_from_matrix(R)

    def set_tint(self, amount: float) -> bool:
        """Blend the arm's colours toward red by `amount` ∈ [0, 1]; True if the colours were resent."""
        level = int(round(float(np.clip(amount, 0.0, 1.0)) * TINT_LEVELS))
        if level == self._tint_level:
            return False
        self._tint_level = level
        a = level / TINT_LEVELS
        for handle, rgb in self._meshes:
            handle.color = rgb255((1 - a) * rgb + a * WARNING_RGB)
        return True


def singularity_tint(mu: float, epsilon: float, span: float = 1.0) -> float:
    """0 when μ ≥ (1 + span) ε, rising linearly to 1 at μ ≤ ε (non-finite μ counts as singular)."""
    if not np.isfinite(mu):
        return 1.0
    return float(np.clip(((1 + span) * epsilon - mu) / (span * epsilon), 0.0, 1.0))
