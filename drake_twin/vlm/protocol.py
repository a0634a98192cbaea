"""The VLM interface the rest of the package talks to, its configuration, and
PNG encoding of images for it (standard library only).

A VLM answers one question about zero or more RGB images with text. When a JSON
``schema`` is given the answer is asked for in that structure (a server that
honours ``response_format`` enforces it; :mod:`drake_twin.vlm.answers` checks it
either way)."""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from drake_twin.errors import VLMError

__all__ = ["VLM", "VLMConfig", "encode_png"]


@runtime_checkable
class VLM(Protocol):
    """Anything that answers a prompt about images with text."""

    def ask(self, prompt: str, images: Sequence[np.ndarray] = (), *, schema: dict | None = None) -> str:
        """Answer ``prompt`` about ``images`` (each ``(H, W, 3)`` uint8 RGB, ``(H, W, 4)``
        RGBA or ``(H, W)`` grey). ``schema``: a JSON schema the answer must follow;
        its ``title`` names it. Raises :class:`~drake_twin.errors.VLMError`."""
        ...


@dataclass
class VLMConfig:
    """An OpenAI-compatible chat-completions server (OpenAI, vLLM, Ollama, LM Studio).

    ``api_key_env`` is the NAME of the environment variable that holds the key
    (the key itself never appears in a config); ``None`` or ``""`` for servers
    without authentication. ``timeout_s`` bounds each HTTP attempt (s);
    ``max_retries`` extra attempts after 5xx / 429 / timeout / connection errors,
    waiting ``retry_backoff_s * 2**k`` (s, at most ``max_backoff_s``) before retry k."""

    base_url: str = "https://api.openai.com/v1"
    model: str = "gpt-4o"
    api_key_env: str | None = "OPENAI_API_KEY"
    timeout_s: float = 60.0
    max_retries: int = 3
    retry_backoff_s: float = 1.0
    max_backoff_s: float = 20.0
    temperature: float = 0.0
    max_tokens: int = 512

    def __post_init__(self):
        if not self.base_url.startswith(("http://", "https://")):
            raise ValueError(f"base_url must start with http:// or https://, got {self.base_url!r}")
        if not self.model:
            raise ValueError("model must name the server's model, e.g. 'gpt-4o' or 'qwen2.5-vl'")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0 s, got {self.timeout_s}")
        if self.max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {self.max_retries}")
        if self.retry_backoff_s < 0 or self.max_backoff_s < 0:
            raise ValueError("retry_backoff_s and max_backoff_s must be >= 0 s")
        if not 0.0 <= self.temperature <= 2.0:
            raise ValueError(f"temperature must be in [0, 2], got {self.temperature}")
        if self.max_tokens < 1:
            raise ValueError(f"max_tokens must be >= 1, got {self.max_tokens}")


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of ``image``: ``(H, W)`` grey, ``(H, W, 3)`` RGB or ``(H, W, 4)`` RGBA,
    uint8 or float in [0, 1]."""
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3 or img.shape[2] not in (1, 3, 4) or img.shape[0] == 0 or img.shape[1] == 0:
        raise VLMError(f"an image for the VLM must be (H, W), (H, W, 3) or (H, W, 4), got shape {np.shape(image)}")
    if img.dtype != np.uint8:
        if not np.issubdtype(img.dtype, np.floating) or not np.all(np.isfinite(img)):
            raise VLMError(f"an image for the VLM must be uint8 or finite float in [0, 1], got {img.dtype}")
        img = np.round(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8)
    h, w, c = img.shape
    colour_type = {1: 0, 3: 2, 4: 6}[c]
    raw = b"".join(b"\x00" + img[row].tobytes() for row in range(h))  # filter type 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
