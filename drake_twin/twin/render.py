"""A small reusable Drake renderer for pose hypotheses of one mesh.

One diagram (a :class:`~pydrake.geometry.SceneGraph` with a headless
``RenderEngineVtk``) holds the mesh as an anchored geometry at the world origin, so
frame O of the mesh is the world frame of the renderer. Hypotheses are rendered by
**moving the camera** (``X_OC``), which costs nothing, through the QueryObject — no
Simulator, no context copies.

Scale without re-registering the mesh: a mesh scaled by ``s`` seen from ``X_OC``
looks exactly like the unit mesh seen from ``X_OC`` with its translation divided by
``s`` (angles are preserved), with every depth multiplied by ``s``. So one unit
mesh serves every scale hypothesis.

Drake's OBJ loader needs normals; the mesh is written to a private temporary
folder with them and kept for the renderer's lifetime: bare for depth, and with its
texture only once a textured mesh's colour is rendered.

Level of detail: llvmpipe's cost per render grows with the triangle count (a 160x120
depth render of a 3000-face mesh took 3.1 ms, of its 1000-face decimation 1.95 ms,
interleaved on the busy 2-core machine), and a small image cannot show more detail
than ~one triangle per few pixels. :meth:`MeshRenderer.simplified` gives a renderer
of a decimated copy for such images (the coarse stage's hypotheses).
"""

from __future__ import annotations

import collections
import logging
import pathlib
import tempfile

import numpy as np
import trimesh

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import CameraIntrinsics

__all__ = ["MeshRenderer"]

_LOG = logging.getLogger(__name__)
_RENDERER_NAME = "hypotheses_vtk"


def _has_texture(mesh: trimesh.Trimesh) -> bool:
    """Whether ``mesh`` carries a UV-mapped texture (what a textured OBJ export writes)."""
    visual = mesh.visual
    return isinstance(visual, trimesh.visual.TextureVisuals) and getattr(visual, "uv", None) is not None


def _write_obj(mesh: trimesh.Trimesh, path: pathlib.Path, textured: bool) -> None:
    """Write ``mesh`` as OBJ with normals, with its texture when ``textured``."""
    if not textured:
        mesh = mesh.copy()
        mesh.visual = trimesh.visual.ColorVisuals()
    text, files = trimesh.exchange.obj.export_obj(
        mesh, include_normals=True, include_color=False, include_texture=textured,
        return_texture=True, mtl_name=f"{path.stem}.mtl")
    for name, data in files.items():
        (path.parent / name).write_bytes(data)
    path.write_text(text)


class _Scene:
    """One SceneGraph with a headless RenderEngineVtk and ``mesh`` (written as OBJ to
    ``folder/name.obj``) anchored at the world origin; ``query`` renders it."""

    def __init__(self, folder: str, name: str, mesh: trimesh.Trimesh, textured: bool, rgba: tuple):
        from pydrake.geometry import (GeometryInstance, MakePhongIllustrationProperties, MakeRenderEngineVtk, Mesh,
                                      PerceptionProperties, RenderEngineVtkParams, RenderLabel, Rgba, SceneGraph)
        from pydrake.math import RigidTransform
        from pydrake.systems.framework import DiagramBuilder

        path = pathlib.Path(folder) / f"{name}.obj"
        _write_obj(mesh, path, textured)
        builder = DiagramBuilder()
        scene_graph = builder.AddSystem(SceneGraph())
        scene_graph.AddRenderer(_RENDERER_NAME, MakeRenderEngineVtk(RenderEngineVtkParams()))
        source_id = scene_graph.RegisterSource("hypotheses")
        instance = GeometryInstance(RigidTransform(), Mesh(str(path), 1.0), "mesh")
        props = PerceptionProperties()
        props.AddProperty("label", "id", RenderLabel(1))
        if not textured:
            props.AddProperty("phong", "diffuse", Rgba(*rgba))
        instance.set_perception_properties(props)
        instance.set_illustration_properties(MakePhongIllustrationProperties(np.asarray(rgba, dtype=float)))
        scene_graph.RegisterAnchoredGeometry(source_id, instance)
        self._diagram = builder.Build()  # the diagram and its context outlive every query
        self._context = self._diagram.CreateDefaultContext()
        self.query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(self._context))
        self.world_id = scene_graph.world_frame_id()


class MeshRenderer:
    """Renders depth (and colour) images of one mesh from arbitrary camera poses.

    mesh : a ``trimesh.Trimesh`` with faces, in its own frame O (any scale).
    rgba : diffuse colour used when the mesh has no texture, ``(4,)`` in [0, 1].
    """

    def __init__(self, mesh: trimesh.Trimesh, *, rgba=(0.7, 0.7, 0.7, 1.0)):
        if not isinstance(mesh, trimesh.Trimesh):
            raise DrakeTwinError(f"MeshRenderer: expected a trimesh.Trimesh, got {type(mesh).__name__}")
        if len(mesh.faces) == 0:
            raise DrakeTwinError("MeshRenderer: the mesh has no faces; a renderable mesh needs triangles")
        self._mesh, self._rgba = mesh, tuple(float(c) for c in rgba)
        self._simplified: dict[int, MeshRenderer] = {}
        self._tmp = tempfile.TemporaryDirectory(prefix="drake_twin_render_")
        self.textured = _has_texture(mesh)
        # Depth and silhouettes need no texture: the scene rendered for them holds the bare
        # mesh, and a textured mesh's scene is built on its first colour render. Writing a
        # 2048x2048 texture as PNG (and VTK reading it back) took ~0.45 s of a textured
        # alignment's setup that renders only depth by default.
        self._depth_scene = _Scene(self._tmp.name, "mesh", mesh, False, self._rgba)
        self._color_scene = None if self.textured else self._depth_scene
        self._cameras: dict = {}
        self._recent_depth: collections.OrderedDict = collections.OrderedDict()

    # Depth renders remembered, latest used last: an alignment renders 16 % of its ~380
    # depth images again with the same inputs (a refined pose scored by the refinement,
    # then re-rendered by the selection; the local search revisiting a rotation).
    RECENT_DEPTH = 16

    @property
    def faces(self) -> int:
        """Triangles of the rendered mesh."""
        return len(self._mesh.faces)

    def simplified(self, max_faces: int) -> "MeshRenderer":
        """A renderer of this mesh reduced to at most ``max_faces`` triangles (open3d's
        quadric decimation, which keeps the shape's outline and volume), built on the
        first call and kept; ``self`` when the mesh has no more faces than that. The copy
        is untextured: for depth and silhouettes, not colour."""
        if not isinstance(max_faces, (int, np.integer)) or max_faces < 4:
            raise DrakeTwinError(f"MeshRenderer.simplified: max_faces must be an integer >= 4, got {max_faces!r}")
        if len(self._mesh.faces) <= max_faces:
            return self
        if max_faces not in self._simplified:
            import open3d as o3d

            o3 = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(self._mesh.vertices, dtype=float)),
                                           o3d.utility.Vector3iVector(np.asarray(self._mesh.faces)))
            o3 = o3.simplify_quadric_decimation(int(max_faces))
            mesh = trimesh.Trimesh(np.asarray(o3.vertices), np.asarray(o3.triangles), process=True)
            if len(mesh.faces) == 0:  # decimation collapsed it: render the original
                return self
            _LOG.debug("simplified %d -> %d faces for small renders", len(self._mesh.faces), len(mesh.faces))
            self._simplified[max_faces] = MeshRenderer(mesh, rgba=self._rgba)
        return self._simplified[max_faces]

    def _camera(self, intrinsics: CameraIntrinsics, near: float, far: float, kind: str):
        from pydrake.geometry import ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera, RenderCameraCore
        from pydrake.math import RigidTransform
        from pydrake.systems.sensors import CameraInfo

        key = (intrinsics, round(near, 9), round(far, 9), kind)
        if key not in self._cameras:
            info = CameraInfo(intrinsics.width, intrinsics.height, intrinsics.fx, intrinsics.fy,
                              intrinsics.cx, intrinsics.cy)
            core = RenderCameraCore(_RENDERER_NAME, info, ClippingRange(near, far), RigidTransform())
            if kind == "depth":
                span = 1e-4 * (far - near)  # strictly inside the clipping range, however far away
                self._cameras[key] = DepthRenderCamera(core, DepthRange(near + span, far - span))
            else:
                self._cameras[key] = ColorRenderCamera(core, False)
            if len(self._cameras) > 64:  # a long-lived renderer must not grow without bound
                self._cameras.pop(next(iter(self._cameras)))
        return self._cameras[key]

    @staticmethod
    def _unit_pose(X_OC: np.ndarray, scale: float):
        from pydrake.math import RigidTransform

        if not scale > 0:
            raise DrakeTwinError(f"MeshRenderer: scale must be positive, got {scale}")
        X = np.array(X_OC, dtype=float)
        X[:3, 3] /= scale
        return RigidTransform(X)

    def render_depth(self, X_OC: np.ndarray, intrinsics: CameraIntrinsics, *, scale: float = 1.0,
                     near: float = 0.01, far: float = 10.0) -> np.ndarray:
        """Depth ``(H, W)`` float32 metres of the mesh scaled by ``scale`` seen from camera
        pose ``X_OC`` (camera in the object frame); NaN where the mesh is not seen.
        ``near`` / ``far`` are the clipping distances in metres at that scale."""
        X_OC = np.asarray(X_OC, dtype=float)
        key = (X_OC.tobytes(), intrinsics.width, intrinsics.height, intrinsics.fx, intrinsics.fy, intrinsics.cx,
               intrinsics.cy, float(scale), float(near), float(far))
        if key in self._recent_depth:  # the same inputs render the same image
            self._recent_depth.move_to_end(key)
            return self._recent_depth[key].copy()
        camera = self._camera(intrinsics, near / scale, far / scale, "depth")
        scene = self._depth_scene
        image = scene.query.RenderDepthImage(camera, scene.world_id, self._unit_pose(X_OC, scale))
        depth = np.array(image.data, dtype=np.float32, copy=True).reshape(intrinsics.height, intrinsics.width)
        depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
        depth *= np.float32(scale)
        self._recent_depth[key] = depth.copy()
        if len(self._recent_depth) > self.RECENT_DEPTH:
            self._recent_depth.popitem(last=False)
        return depth

    def render_color(self, X_OC: np.ndarray, intrinsics: CameraIntrinsics, *, scale: float = 1.0,
                     near: float = 0.01, far: float = 10.0) -> np.ndarray:
        """RGB ``(H, W, 3)`` uint8 image of the scaled mesh from ``X_OC`` (see :meth:`render_depth`)."""
        camera = self._camera(intrinsics, near / scale, far / scale, "color")
        if self._color_scene is None:  # a textured mesh's first colour render: its textured scene
            self._color_scene = _Scene(self._tmp.name, "textured", self._mesh, True, self._rgba)
        scene = self._color_scene
        image = scene.query.RenderColorImage(camera, scene.world_id, self._unit_pose(X_OC, scale))
        return np.array(image.data, copy=True).reshape(intrinsics.height, intrinsics.width, 4)[..., :3]
