"""Mesh sources: fit, library (mesh file), Hunyuan3D over HTTP against a local server."""

import base64
import builtins
import http.server
import json
import threading

import cv2
import numpy as np
import pytest
import trimesh

from drake_twin.config import load_config
from drake_twin.errors import AdapterUnavailableError, ConfigError, DrakeTwinError, ModelError
from drake_twin.twin.mesh_source import MeshSourceConfig, make_mesh_source


def _box_cloud(seed=0):
    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    box.apply_translation([0.0, 0.0, 0.02])
    pts, face = trimesh.sample.sample_surface(box, 4000, seed=seed)
    keep = box.face_normals[face] @ np.array([0.5, -0.3, 0.5]) > 0
    return pts[keep] + np.random.default_rng(seed).normal(0, 0.001, (keep.sum(), 3))


def test_fit_source_returns_pose_and_true_scale():
    source = make_mesh_source(load_config(MeshSourceConfig, "kind: fit\nfit: {noise: 0.001}\n"))
    out = source.mesh_for(label="box", color_crop=None, cloud_W=_box_cloud())
    assert out.source == "fit" and out.kind == "box" and out.true_scale
    # Extents within 3 mm of the true box (the fit's tolerance, see test_fit.py).
    np.testing.assert_allclose(sorted(out.mesh.extents), [0.04, 0.06, 0.1], atol=3e-3)
    np.testing.assert_allclose(out.X_WO[:3, 3], [0, 0, 0], atol=3e-3)
    with pytest.raises(DrakeTwinError, match="needs the point cloud"):
        source.mesh_for(label="box", color_crop=None, cloud_W=None)


def test_library_source_loads_a_mesh_file(tmp_path):
    path = tmp_path / "mug.obj"
    path.write_text(trimesh.exchange.obj.export_obj(trimesh.creation.cylinder(0.04, 0.1), include_normals=True))
    source = make_mesh_source(MeshSourceConfig(kind="library", library={"white mug": str(path)}))
    out = source.mesh_for(label="white mug", color_crop=None, cloud_W=None)
    assert out.X_WO is None and out.true_scale and out.kind == "mug"
    assert out.mesh.extents[2] == pytest.approx(0.1, abs=1e-6)  # OBJ keeps 6+ digits
    with pytest.raises(ModelError, match="does not exist"):
        make_mesh_source(MeshSourceConfig(kind="library", library={"x": str(tmp_path / "no.obj")})).mesh_for(
            label="x", color_crop=None, cloud_W=None)


def test_unknown_kind_and_keys_are_config_errors():
    with pytest.raises(ConfigError, match="Valid choices"):
        load_config(MeshSourceConfig, "kind: magic\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(MeshSourceConfig, "kind: fit\nurl: x\n")


def test_hunyuan3d_unconfigured_says_what_to_do(monkeypatch):
    real_import = builtins.__import__

    def no_hy3dgen(name, *args, **kwargs):
        if name.startswith("hy3dgen"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_hy3dgen)
    with pytest.raises(AdapterUnavailableError, match="hunyuan3d_url.*hy3dgen"):
        make_mesh_source(MeshSourceConfig(kind="hunyuan3d"))
    with pytest.raises(AdapterUnavailableError, match="http"):
        make_mesh_source(MeshSourceConfig(kind="hunyuan3d", hunyuan3d_url="localhost:8081"))


@pytest.fixture
def glb_server():
    glb = trimesh.creation.box(extents=(1.0, 0.5, 0.25)).export(file_type="glb")
    seen = {}

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_POST(self):  # noqa: N802 (http.server API)
            body = self.rfile.read(int(self.headers["Content-Length"]))
            seen["path"], seen["body"] = self.path, json.loads(body)
            status, payload = (200, glb) if self.path == "/generate" else (404, b"no")
            self.send_response(status)
            self.send_header("Content-Length", str(len(payload)))
            self.end_headers()
            self.wfile.write(payload)

        def log_message(self, *args):
            pass

    server = http.server.HTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}", seen
    server.shutdown()
    server.server_close()


def test_hunyuan3d_http_round_trip(glb_server):
    url, seen = glb_server
    crop = np.zeros((32, 48, 3), dtype=np.uint8)
    crop[..., 0] = 200  # red in RGB
    source = make_mesh_source(MeshSourceConfig(kind="hunyuan3d", hunyuan3d_url=url, hunyuan3d_timeout_s=10,
                                               hunyuan3d_options={"seed": 7}))
    out = source.mesh_for(label="blue cup", color_crop=crop, cloud_W=None)
    assert out.source == "hunyuan3d" and not out.true_scale and out.X_WO is None
    np.testing.assert_allclose(sorted(out.mesh.extents), [0.25, 0.5, 1.0], atol=1e-6)  # GLB float32
    assert seen["path"] == "/generate" and seen["body"]["seed"] == 7
    image = cv2.imdecode(np.frombuffer(base64.b64decode(seen["body"]["image"]), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (32, 48, 3) and image[0, 0, 2] == 200  # PNG is lossless; BGR on decode
    with pytest.raises(DrakeTwinError, match=r"\(H, W, 3\) uint8"):
        source.mesh_for(label="cup", color_crop=np.zeros((4, 4)), cloud_W=None)


def test_hunyuan3d_server_errors_are_clear(glb_server):
    url, _ = glb_server
    source = make_mesh_source(MeshSourceConfig(kind="hunyuan3d", hunyuan3d_url=url + "/wrong", hunyuan3d_timeout_s=5))
    with pytest.raises(ModelError, match="HTTP 404"):
        source.mesh_for(label="cup", color_crop=np.zeros((16, 16, 3), np.uint8), cloud_W=None)
    dead = make_mesh_source(MeshSourceConfig(kind="hunyuan3d", hunyuan3d_url="http://127.0.0.1:9", hunyuan3d_timeout_s=2))
    with pytest.raises(ModelError, match="failed"):
        dead.mesh_for(label="cup", color_crop=np.zeros((16, 16, 3), np.uint8), cloud_W=None)


def test_library_source_unknown_label_lists_objects():
    source = make_mesh_source(MeshSourceConfig(kind="library"))
    with pytest.raises(ModelError, match="Valid objects"):
        source.mesh_for(label="flux capacitor", color_crop=None, cloud_W=None)
