"""A small reusable renderer for pose hypotheses of one mesh.

Colour: one diagram (a :class:`~pydrake.geometry.SceneGraph` with a headless
``RenderEngineVtk``) holds the mesh as an anchored geometry at the world origin, so
frame O of the mesh is the world frame of the renderer. Hypotheses are rendered by
**moving the camera** (``X_OC``), which costs nothing, through the QueryObject — no
Simulator, no context copies.

Depth (what the alignment renders ~380 times per object): by default one ray per
pixel cast on the mesh with open3d's ``RaycastingScene`` (Embree), only over the
pixels within the bounds of the mesh's projected convex hull, each ray starting on the
near clipping plane, so the image is the one VTK rasterises — the same pixel centres
(pixel ``(u, v)`` looks through ``(u + 0.5, v + 0.5)``, as Drake's ``CameraInfo``), the
silhouettes agreeing in all but ~0.01 % of the pixels and the depths within 1e-6 m at
the 99th percentile (tests/test_render.py) — in less time (a 160x120 image of a
3000-face mesh 0.7-0.8 ms against VTK's 1.1-5.8 ms on this 2-core machine; alignment
0.75, coarse stage 0.63 of the time: ``benchmarks/results/align_speed.md``, session 9),
and each pixel names its triangle and barycentric point (:meth:`MeshRenderer.render_surface`:
a textured mesh's exact texel). ``depth_engine="vtk"`` renders depth with Drake's
engine instead.

Scale without re-registering the mesh: a mesh scaled by ``s`` seen from ``X_OC``
looks exactly like the unit mesh seen from ``X_OC`` with its translation divided by
``s`` (angles are preserved), with every depth multiplied by ``s``. So one unit
mesh serves every scale hypothesis.

Drake's OBJ loader needs normals; the mesh is written to a private temporary
folder with them and kept for the renderer's lifetime: bare for depth, and with its
texture only once a textured mesh's colour is rendered.

Level of detail: llvmpipe's cost per render grows with the triangle count (a 160x120
VTK depth render of a 3000-face mesh took 3.1 ms, of its 1000-face decimation 1.95 ms,
interleaved on the busy 2-core machine; a ray cast's cost grows with the pixels cast,
only logarithmically with the triangles), and a small image cannot show more detail
than ~one triangle per few pixels. :meth:`MeshRenderer.simplified` gives a renderer
of a decimated copy for such images (the coarse stage's hypotheses of big meshes).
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

__all__ = ["MeshRenderer", "SurfaceImage", "DEPTH_ENGINES"]

DEPTH_ENGINES = ("raycast", "vtk")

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


class SurfaceImage:
    """What each pixel of a ray-cast image shows: ``depth (H, W)`` float32 metres (NaN:
    nothing), the mesh triangle ``face (H, W)`` int32 (-1: none) and the hit's barycentric
    coordinates ``bary (H, W, 2)`` float32 ``(b1, b2)`` in it: the point is
    ``(1 - b1 - b2) v0 + b1 v1 + b2 v2`` of the face's vertices ``(v0, v1, v2)``.

    A ray-cast image fills ``face`` and ``bary`` from its hits on first access: most of an
    alignment's ~400 renders are used for their depth only, and the two full-size images
    cost more than the depth itself (at 320x240 ~0.5 ms of allocation and copies on this
    2-core machine; 85 of ~440 renders of a textured mug are asked for their surface)."""

    __slots__ = ("depth", "_face", "_bary", "_hits")

    def __init__(self, depth: np.ndarray, face: np.ndarray | None, bary: np.ndarray | None, *, hits=None):
        self.depth, self._face, self._bary = depth, face, bary
        self._hits = hits  # (window, seen, primitive ids, uvs) of a ray cast: face and bary built from it

    def _fill(self) -> None:
        (v0, v1, u0, u1), seen, ids, uvs = self._hits
        shape = self.depth.shape
        self._face = np.full(shape, -1, dtype=np.int32)
        self._bary = np.zeros(shape + (2,), dtype=np.float32)
        self._face[v0:v1, u0:u1] = np.where(seen, ids.astype(np.int32), -1).reshape(v1 - v0, u1 - u0)
        self._bary[v0:v1, u0:u1] = np.where(seen[:, None], uvs, 0.0).reshape(v1 - v0, u1 - u0, 2)
        self._hits = None

    @property
    def face(self) -> np.ndarray:
        if self._face is None:
            self._fill()
        return self._face

    @property
    def bary(self) -> np.ndarray:
        if self._bary is None:
            self._fill()
        return self._bary

    def seen(self) -> tuple[np.ndarray, np.ndarray]:
        """``(face (N,), bary (N, 2))`` at the pixels the render saw (a finite depth as
        rendered), in row-major order (``face[np.isfinite(depth)]``, ``bary[...]``), straight
        from a ray cast's hits: the full-size images are not built."""
        if self._hits is None:
            seen = np.isfinite(self.depth)
            return self.face[seen], self.bary[seen]
        # the window's pixels in row-major order are the image's, and only they can be finite
        _, seen, ids, uvs = self._hits
        return ids[seen].astype(np.int32), uvs[seen]

    def copy(self) -> "SurfaceImage":
        """A copy: its own depth image; a ray cast's hits, never written, shared until filled."""
        if self._hits is not None:
            return SurfaceImage(self.depth.copy(), None, None, hits=self._hits)
        return SurfaceImage(self.depth.copy(), self.face.copy(), self.bary.copy())


class _RaycastDepth:
    """Depth images of ``mesh`` (frame O, unit scale) by casting one ray per pixel with
    open3d's ``RaycastingScene``; only the pixels within the bounds of the mesh's projected
    convex hull are cast."""

    def __init__(self, mesh: trimesh.Trimesh):
        import open3d as o3d

        self._o3d = o3d
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
                                  o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)))
        # the convex hull's vertices bound the image the mesh can cover (tighter than its box)
        try:
            self._corners_O = np.asarray(mesh.convex_hull.vertices, dtype=float)
        except Exception:  # noqa: BLE001 - a flat or degenerate mesh (qhull fails): its box corners
            lo, hi = np.asarray(mesh.bounds, dtype=float)
            self._corners_O = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                        for z in (lo[2], hi[2])])
        self._directions: dict = {}

    def _directions_C(self, intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame ray directions through the pixel centres, unit z, as their x of each
        column ``(W,)`` and y of each row ``(H,)`` (a pinhole's directions are separable)."""
        if intrinsics not in self._directions:
            x = (np.arange(intrinsics.width) + 0.5 - intrinsics.cx) / intrinsics.fx
            y = (np.arange(intrinsics.height) + 0.5 - intrinsics.cy) / intrinsics.fy
            self._directions[intrinsics] = (x, y)
            if len(self._directions) > 16:  # bounded for a long-lived renderer
                self._directions.pop(next(iter(self._directions)))
        return self._directions[intrinsics]

    def _window(self, R_OC: np.ndarray, p_OC: np.ndarray, intrinsics: CameraIntrinsics, near: float):
        """``(v0, v1, u0, u1)``: the pixels the convex hull can cover; the whole image when a
        hull vertex is not in front of the near plane."""
        p_C = (self._corners_O - p_OC) @ R_OC
        if not np.all(p_C[:, 2] > near):
            return 0, intrinsics.height, 0, intrinsics.width
        u = intrinsics.fx * p_C[:, 0] / p_C[:, 2] + intrinsics.cx - 0.5  # the pixel whose centre it is
        v = intrinsics.fy * p_C[:, 1] / p_C[:, 2] + intrinsics.cy - 0.5
        return (max(int(np.floor(v.min())), 0), min(int(np.ceil(v.max())) + 1, intrinsics.height),
                max(int(np.floor(u.min())), 0), min(int(np.ceil(u.max())) + 1, intrinsics.width))

    def render(self, X_OC: np.ndarray, intrinsics: CameraIntrinsics, near: float, far: float) -> SurfaceImage:
        """The :class:`SurfaceImage` of the unit mesh from ``X_OC``, its camera-z depth in
        unit-mesh units, NaN where no surface lies between ``near`` and ``far``."""
        R_OC, p_OC = X_OC[:3, :3], X_OC[:3, 3]
        shape = (intrinsics.height, intrinsics.width)
        depth = np.full(shape, np.nan, dtype=np.float32)
        v0, v1, u0, u1 = self._window(R_OC, p_OC, intrinsics, near)
        if v1 <= v0 or u1 <= u0:
            return SurfaceImage(depth, np.full(shape, -1, dtype=np.int32), np.zeros(shape + (2,), dtype=np.float32))
        x_C, y_C = self._directions_C(intrinsics)
        # d_O = R_OC (x, y, 1): broadcast over the window's columns and rows (no BLAS product)
        d_O = ((y_C[v0:v1, None] * R_OC[:, 1] + R_OC[:, 2])[:, None, :]
               + (x_C[u0:u1, None] * R_OC[:, 0])[None, :, :]).reshape(-1, 3)
        rays = np.empty((len(d_O), 6), dtype=np.float32)
        rays[:, :3] = p_OC + near * d_O  # on the near plane: what VTK's near clipping cuts away is not hit
        rays[:, 3:] = d_O
        hits = self._scene.cast_rays(self._o3d.core.Tensor.from_numpy(rays))
        z = near + hits["t_hit"].numpy().astype(float)  # directions have unit camera z: the hit distance is depth
        seen = z < far
        z[~seen] = np.nan
        depth[v0:v1, u0:u1] = z.reshape(v1 - v0, u1 - u0)
        return SurfaceImage(depth, None, None,
                            hits=((v0, v1, u0, u1), seen, hits["primitive_ids"].numpy(), hits["primitive_uvs"].numpy()))


class MeshRenderer:
    """Renders depth (and colour) images of one mesh from arbitrary camera poses.

    mesh : a ``trimesh.Trimesh`` with faces, in its own frame O (any scale).
    rgba : diffuse colour used when the mesh has no texture, ``(4,)`` in [0, 1].
    depth_engine : ``"raycast"`` (open3d's Embree ray casting, the default) or ``"vtk"``
        (Drake's RenderEngineVtk) for depth images; colour is always rendered by VTK.
    """

    def __init__(self, mesh: trimesh.Trimesh, *, rgba=(0.7, 0.7, 0.7, 1.0), depth_engine: str = "raycast"):
        if not isinstance(mesh, trimesh.Trimesh):
            raise DrakeTwinError(f"MeshRenderer: expected a trimesh.Trimesh, got {type(mesh).__name__}")
        if len(mesh.faces) == 0:
            raise DrakeTwinError("MeshRenderer: the mesh has no faces; a renderable mesh needs triangles")
        if depth_engine not in DEPTH_ENGINES:
            raise DrakeTwinError(f"MeshRenderer: unknown depth_engine {depth_engine!r}; valid: {list(DEPTH_ENGINES)}")
        self._mesh, self._rgba = mesh, tuple(float(c) for c in rgba)
        self.depth_engine = depth_engine
        self._simplified: dict[int, MeshRenderer] = {}
        self._tmp = tempfile.TemporaryDirectory(prefix="drake_twin_render_")
        self.textured = _has_texture(mesh)
        # Depth and silhouettes need no texture: the scene rendered for them holds the bare
        # mesh, and a textured mesh's scene is built on its first colour render. Writing a
        # 2048x2048 texture as PNG (and VTK reading it back) took ~0.45 s of a textured
        # alignment's setup that renders only depth by default.
        self._raycast = _RaycastDepth(mesh) if depth_engine == "raycast" else None
        self._depth_scene = None if self._raycast else _Scene(self._tmp.name, "mesh", mesh, False, self._rgba)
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
            self._simplified[max_faces] = MeshRenderer(mesh, rgba=self._rgba, depth_engine=self.depth_engine)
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
    def _unit_matrix(X_OC: np.ndarray, scale: float) -> np.ndarray:
        """The camera pose ``(4, 4)`` for the unit mesh: the translation divided by ``scale``."""
        if not scale > 0:
            raise DrakeTwinError(f"MeshRenderer: scale must be positive, got {scale}")
        X = np.array(X_OC, dtype=float)
        X[:3, 3] /= scale
        return X


    def render_depth(self, X_OC: np.ndarray, intrinsics: CameraIntrinsics, *, scale: float = 1.0,
                     near: float = 0.01, far: float = 10.0) -> np.ndarray:
        """Depth ``(H, W)`` float32 metres of the mesh scaled by ``scale`` seen from camera
        pose ``X_OC`` (camera in the object frame); NaN where the mesh is not seen.
        ``near`` / ``far`` are the clipping distances in metres at that scale."""
        return self._render(X_OC, intrinsics, scale, near, far).depth.copy()

    def render_surface(self, X_OC: np.ndarray, intrinsics: CameraIntrinsics, *, scale: float = 1.0,
                       near: float = 0.01, far: float = 10.0) -> SurfaceImage:
        """The :class:`SurfaceImage` (depth in metres, triangle and barycentric coordinates
        per pixel) of :meth:`render_depth`'s image: with the mesh's UVs, its exact texture
        colour. Needs ``depth_engine="raycast"`` (VTK's label image names geometries, not
        triangles)."""
        if self._raycast is None:
            raise DrakeTwinError("MeshRenderer.render_surface: needs depth_engine='raycast' (this renderer "
                                 f"renders depth with {self.depth_engine!r})")
        return self._render(X_OC, intrinsics, scale, near, far).copy()

    def _render(self, X_OC, intrinsics: CameraIntrinsics, scale: float, near: float, far: float) -> SurfaceImage:
        """The remembered or a new image (not to be written into: the memo holds it)."""
        X_OC = np.asarray(X_OC, dtype=float)
        key = (X_OC.tobytes(), intrinsics.width, intrinsics.height, intrinsics.fx, intrinsics.fy, intrinsics.cx,
               intrinsics.cy, float(scale), float(near), float(far))
        if key in self._recent_depth:  # the same inputs render the same image
            self._recent_depth.move_to_end(key)
            return self._recent_depth[key]
        X_unit = self._unit_matrix(X_OC, scale)  # checks the scale before anything divides by it
        if self._raycast is not None:
            image = self._raycast.render(X_unit, intrinsics, near / scale, far / scale)
            image.depth[:] *= np.float32(scale)
        else:
            from pydrake.math import RigidTransform

            camera = self._camera(intrinsics, near / scale, far / scale, "depth")
            scene = self._depth_scene
            rendered = scene.query.RenderDepthImage(camera, scene.world_id, RigidTransform(X_unit))
            depth = np.array(rendered.data, dtype=np.float32, copy=True).reshape(intrinsics.height, intrinsics.width)
            depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
            depth *= np.float32(scale)
            image = SurfaceImage(depth, np.empty((0, 0), np.int32), np.empty((0, 0, 2), np.float32))
        self._recent_depth[key] = image
        if len(self._recent_depth) > self.RECENT_DEPTH:
            self._recent_depth.popitem(last=False)
        return image

    def render_color(self, X_OC: np.ndarray, intrinsics: CameraIntrinsics, *, scale: float = 1.0,
                     near: float = 0.01, far: float = 10.0) -> np.ndarray:
        """RGB ``(H, W, 3)`` uint8 image of the scaled mesh from ``X_OC`` (see :meth:`render_depth`)."""
        from pydrake.math import RigidTransform

        X_unit = self._unit_matrix(X_OC, scale)
        camera = self._camera(intrinsics, near / scale, far / scale, "color")
        if self._color_scene is None:  # the first colour render: a (textured) mesh's VTK scene
            self._color_scene = _Scene(self._tmp.name, "textured" if self.textured else "mesh", self._mesh,
                                       self.textured, self._rgba)
        scene = self._color_scene
        image = scene.query.RenderColorImage(camera, scene.world_id, RigidTransform(X_unit))
        return np.array(image.data, copy=True).reshape(intrinsics.height, intrinsics.width, 4)[..., :3]
