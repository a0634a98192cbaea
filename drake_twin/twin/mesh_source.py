"""Where a twin's mesh comes from: fitted to the cloud, a library mesh, or generated.

Every source answers :meth:`MeshSource.mesh_for` with a :class:`SourceMesh`. What
the pipeline does next depends on what the source knows:

* ``fit`` (offline default): mesh at true scale AND its pose ``X_WO`` from the
  cloud — alignment can be skipped.
* ``library``: a known mesh (object-library name or a mesh file) in its own frame
  at true scale — alignment recovers the pose.
* ``hunyuan3d``: a generated mesh from the colour crop, in its canonical frame at
  unit scale — alignment recovers scale and pose. Talks to the Hunyuan3D-2 API
  server (``POST {url}/generate`` with a base64 PNG, answers GLB bytes), or runs the
  local ``hy3dgen`` package with a weights folder. Nothing is fetched from a hub.
"""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import logging
import pathlib
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
import trimesh

from drake_twin.errors import AdapterUnavailableError, DrakeTwinError, ModelError, choices
from drake_twin.twin.fit import FitConfig, fit_mesh

__all__ = ["SourceMesh", "MeshSource", "MeshSourceConfig", "make_mesh_source",
           "FitMeshSource", "LibraryMeshSource", "Hunyuan3DMeshSource"]

log = logging.getLogger(__name__)

_MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")


@dataclass(frozen=True)
class SourceMesh:
    """mesh: in its own frame M (metres when ``true_scale``). X_WO: (4, 4) pose of M in
    world when the source knows it (fit), else None. kind: primitive kind, library
    name or 'generated'. residual_rms: m, cloud to mesh (fit only)."""

    mesh: trimesh.Trimesh
    source: str
    kind: str
    true_scale: bool
    X_WO: np.ndarray | None = None
    residual_rms: float | None = None


class MeshSource(Protocol):
    def mesh_for(self, *, label: str, color_crop: np.ndarray | None, cloud_W: np.ndarray | None,
                 table_height: float = 0.0, table_normal=(0.0, 0.0, 1.0)) -> SourceMesh:
        """Mesh for the object ``label``: ``color_crop (H, W, 3) uint8`` RGB of its image
        region, ``cloud_W (N, 3)`` its points in world, the table plane ``n · p = h``."""
        ...


@dataclass(frozen=True)
class MeshSourceConfig:
    """kind: which source. fit: settings of the fitted source. library: label →
    object-library name or mesh file (labels not listed are tried as library names,
    spaces as underscores). hunyuan3d_url: API server base URL (``http://host:8081``);
    hunyuan3d_weights: local weights folder for the ``hy3dgen`` package (used when no
    URL is given). hunyuan3d_timeout_s: generation takes minutes on a GPU.
    hunyuan3d_options: extra JSON fields of the request (e.g. ``{seed: 1234}``)."""

    kind: Literal["fit", "library", "hunyuan3d"] = "fit"
    fit: FitConfig = dataclasses.field(default_factory=FitConfig)
    library: dict[str, str] = dataclasses.field(default_factory=dict)
    hunyuan3d_url: str | None = None
    hunyuan3d_weights: pathlib.Path | None = None
    hunyuan3d_timeout_s: float = 900.0
    hunyuan3d_options: dict[str, Any] = dataclasses.field(default_factory=dict)


class FitMeshSource:
    """Primitive / symmetry-completed fit to the cloud (:func:`drake_twin.twin.fit.fit_mesh`)."""

    def __init__(self, config: FitConfig | None = None) -> None:
        self.config = config or FitConfig()

    def mesh_for(self, *, label: str, color_crop=None, cloud_W=None, table_height: float = 0.0,
                 table_normal=(0.0, 0.0, 1.0)) -> SourceMesh:
        if cloud_W is None:
            raise DrakeTwinError(f"mesh source 'fit' needs the point cloud of {label!r}; got none")
        fitted = fit_mesh(cloud_W, table_height=table_height, table_normal=table_normal, config=self.config)
        return SourceMesh(fitted.mesh, "fit", fitted.kind, True, fitted.X_WO, fitted.residual_rms)


class LibraryMeshSource:
    """A known mesh by label: an object-library name (``drake_twin.objects``) or a file."""

    def __init__(self, mapping: dict[str, str] | None = None) -> None:
        self.mapping = dict(mapping or {})

    def mesh_for(self, *, label: str, color_crop=None, cloud_W=None, table_height: float = 0.0,
                 table_normal=(0.0, 0.0, 1.0)) -> SourceMesh:
        target = self.mapping.get(label, label.strip().lower().replace(" ", "_"))
        if target.lower().endswith(_MESH_SUFFIXES):
            path = pathlib.Path(target)
            if not path.is_file():
                raise ModelError(f"library mesh for {label!r}: file '{path}' does not exist")
            return SourceMesh(_load_mesh(path.read_bytes(), path.suffix[1:], str(path)), "library", path.stem, True)
        from drake_twin.objects import get_object, list_objects

        names = list_objects()
        if target not in names:
            raise ModelError(f"no library mesh for {label!r} (looked up {target!r}). "
                             f"Valid objects: {choices(names)}; or map the label to a mesh file")
        obj = get_object(target)
        mesh = _load_mesh(obj.visual_mesh.read_bytes(), obj.visual_mesh.suffix[1:], str(obj.visual_mesh))
        return SourceMesh(mesh, "library", target, True)


class Hunyuan3DMeshSource:
    """Hunyuan3D 2.0: image → mesh (canonical frame, unit scale), by its API server or
    the local ``hy3dgen`` package."""

    def __init__(self, config: MeshSourceConfig) -> None:
        self.config = config
        self._pipeline = None
        if config.hunyuan3d_url:
            if not config.hunyuan3d_url.startswith(("http://", "https://")):
                raise AdapterUnavailableError(f"hunyuan3d_url {config.hunyuan3d_url!r} must start with http:// or https://")
            return
        try:
            from hy3dgen.shapegen import Hunyuan3DDiTFlowMatchingPipeline
        except ImportError:
            raise AdapterUnavailableError(
                "mesh source 'hunyuan3d' is not configured: set mesh_source.hunyuan3d_url to a running "
                "Hunyuan3D-2 API server (python api_server.py --port 8081 in the Hunyuan3D-2 repo), or "
                "install the local package hy3dgen (pip install git+https://github.com/Tencent/Hunyuan3D-2) and "
                "set mesh_source.hunyuan3d_weights"
            ) from None
        weights = config.hunyuan3d_weights
        if weights is None or not pathlib.Path(weights).is_dir():
            raise AdapterUnavailableError(
                f"mesh source 'hunyuan3d': hy3dgen is installed but hunyuan3d_weights ({weights}) is not a "
                "folder; download the Hunyuan3D-2 weights there (nothing is fetched at run time)")
        self._pipeline = Hunyuan3DDiTFlowMatchingPipeline.from_pretrained(str(weights))

    def mesh_for(self, *, label: str, color_crop=None, cloud_W=None, table_height: float = 0.0,
                 table_normal=(0.0, 0.0, 1.0)) -> SourceMesh:
        crop = _check_crop(color_crop, label)
        start = time.perf_counter()
        if self._pipeline is not None:
            from PIL import Image

            log.info("hunyuan3d: generating %r locally", label)
            mesh = self._pipeline(image=Image.fromarray(crop))[0]
        else:
            mesh = _load_mesh(self._request(crop, label), "glb", f"Hunyuan3D answer for {label!r}")
        log.info("hunyuan3d: %r done in %.1f s (%d faces)", label, time.perf_counter() - start, len(mesh.faces))
        return SourceMesh(mesh, "hunyuan3d", "generated", False)

    def _request(self, crop: np.ndarray, label: str) -> bytes:
        import cv2

        ok, png = cv2.imencode(".png", cv2.cvtColor(crop, cv2.COLOR_RGB2BGR))
        if not ok:
            raise ModelError(f"hunyuan3d: could not encode the crop of {label!r} as PNG")
        body = json.dumps({"image": base64.b64encode(png.tobytes()).decode("ascii"), **self.config.hunyuan3d_options})
        url = self.config.hunyuan3d_url.rstrip("/") + "/generate"
        request = urllib.request.Request(url, data=body.encode(), headers={"Content-Type": "application/json"})
        log.info("hunyuan3d: POST %s for %r (timeout %.0f s)", url, label, self.config.hunyuan3d_timeout_s)
        try:
            with urllib.request.urlopen(request, timeout=self.config.hunyuan3d_timeout_s) as response:
                chunks, received, next_log = [], 0, 1 << 20
                while chunk := response.read(1 << 16):
                    chunks.append(chunk)
                    received += len(chunk)
                    if received >= next_log:
                        log.info("hunyuan3d: received %.1f MB", received / 2 ** 20)
                        next_log *= 2
        except urllib.error.HTTPError as exc:
            raise ModelError(f"hunyuan3d server {url} answered HTTP {exc.code}: {exc.read()[:200]!r}") from None
        except (urllib.error.URLError, TimeoutError, OSError) as exc:
            raise ModelError(f"hunyuan3d server {url} failed: {exc}") from None
        return b"".join(chunks)


def _check_crop(color_crop, label: str) -> np.ndarray:
    if color_crop is None:
        raise DrakeTwinError(f"mesh source 'hunyuan3d' needs the colour crop of {label!r}; got none")
    crop = np.asarray(color_crop)
    if crop.ndim != 3 or crop.shape[2] != 3 or crop.dtype != np.uint8 or min(crop.shape[:2]) < 8:
        raise DrakeTwinError(f"colour crop of {label!r} must be (H, W, 3) uint8 of at least 8x8, "
                             f"got {crop.shape} {crop.dtype}")
    return crop


def _load_mesh(data: bytes, file_type: str, what: str) -> trimesh.Trimesh:
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=file_type, force="mesh")
    except Exception as exc:  # trimesh raises many types on malformed files
        raise ModelError(f"{what}: not a readable {file_type} mesh ({exc})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ModelError(f"{what}: {file_type} file holds no triangles")
    return loaded


def make_mesh_source(config: MeshSourceConfig | None = None) -> MeshSource:
    """The source named by ``config.kind``; adapters fail here, at construction."""
    config = config or MeshSourceConfig()
    if config.kind == "fit":
        return FitMeshSource(config.fit)
    if config.kind == "library":
        return LibraryMeshSource(config.library)
    if config.kind == "hunyuan3d":
        return Hunyuan3DMeshSource(config)
    raise DrakeTwinError(f"unknown mesh source {config.kind!r}. Valid choices: {choices(['fit', 'library', 'hunyuan3d'])}")
