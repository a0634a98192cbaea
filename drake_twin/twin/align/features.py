"""DINOv2 appearance features for the coarse stage (the paper's comparison).

Constructed only when ``AlignConfig.features == "dinov2"``; construction fails with
:class:`~drake_twin.errors.AdapterUnavailableError` naming what is missing. Weights
are given by path, never fetched: a TorchScript file (``torch.jit.save`` of a DINOv2
ViT) or a Hugging Face model folder (``config.json`` + weights, read with
``transformers``).
"""

from __future__ import annotations

import pathlib

import numpy as np

from drake_twin.errors import AdapterUnavailableError

__all__ = ["DinoV2Features"]

_INSTALL = "pip install torch==2.13.0 (CPU build; add transformers for a Hugging Face folder)"
_MEAN = np.array([0.485, 0.456, 0.406])
_STD = np.array([0.229, 0.224, 0.225])


class DinoV2Features:
    """Cosine similarity of DINOv2 CLS features between rendered and observed crops.

    weights : path to the DINOv2 weights (TorchScript file or Hugging Face folder).
    """

    def __init__(self, weights: str | pathlib.Path | None, *, device: str = "cpu", input_size: int = 224):
        if weights is None:
            raise AdapterUnavailableError(
                "DINOv2 features are configured (align features: dinov2) but no weights path is set: "
                "set dinov2_weights to a TorchScript file or a Hugging Face DINOv2 folder, "
                f"and install torch: {_INSTALL}")
        path = pathlib.Path(weights)
        try:
            import torch
        except ImportError:
            raise AdapterUnavailableError(
                f"DINOv2 features need torch, which is not installed: {_INSTALL}; weights expected at '{path}'") from None
        if not path.exists():
            raise AdapterUnavailableError(
                f"DINOv2 weights '{path}' do not exist; give dinov2_weights as a TorchScript file or a "
                "Hugging Face DINOv2 folder (nothing is downloaded at run time)")
        self._torch = torch
        self._size = int(input_size)
        self._device = device
        if path.is_dir():
            try:
                from transformers import AutoModel
            except ImportError:
                raise AdapterUnavailableError(
                    f"'{path}' is a Hugging Face folder, which needs transformers: pip install transformers") from None
            model = AutoModel.from_pretrained(str(path), local_files_only=True)
            self._forward = lambda x: model(pixel_values=x).last_hidden_state[:, 0]
        else:
            model = torch.jit.load(str(path), map_location=device)
            self._forward = lambda x: model(x)
        self._model = model.eval().to(device)

    def embed(self, images: np.ndarray) -> np.ndarray:
        """Unit CLS features ``(N, D)`` of RGB images ``(N, H, W, 3)`` uint8."""
        torch = self._torch
        x = (np.asarray(images, dtype=np.float32) / 255.0 - _MEAN) / _STD
        tensor = torch.from_numpy(x.astype(np.float32)).permute(0, 3, 1, 2).to(self._device)
        tensor = torch.nn.functional.interpolate(tensor, size=(self._size, self._size), mode="bilinear",
                                                 align_corners=False)
        with torch.no_grad():
            out = self._forward(tensor)
        out = out.reshape(out.shape[0], -1).cpu().numpy().astype(float)
        return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)

    def similarity(self, rendered: np.ndarray, observed: np.ndarray) -> np.ndarray:
        """Cosine similarities ``(N,)`` of ``rendered (N, H, W, 3)`` to one ``observed (H, W, 3)``."""
        features = self.embed(np.concatenate([np.asarray(rendered), np.asarray(observed)[None]], axis=0))
        return features[:-1] @ features[-1]
