"""OpenAI-compatible chat-completions client on the standard library (urllib).

``POST {base_url}/chat/completions`` with the prompt and images (base64 PNG data
URLs in ``image_url`` content parts) and, when a schema is given,
``response_format: {"type": "json_schema", ...}``. Each attempt is bounded by
``timeout_s``; 5xx, 429, timeouts and connection errors are retried up to
``max_retries`` times with exponential backoff; other 4xx are not retried.

The API key is read from the environment variable *named* by
``VLMConfig.api_key_env`` and sent as ``Authorization: Bearer``. It is never
logged, and any server text quoted in an error has it redacted. Constructing
the client does not contact the server.
"""

from __future__ import annotations

import base64
import http.client
import ipaddress
import json
import logging
import os
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from typing import Mapping, Sequence

import numpy as np

from drake_twin.errors import AdapterUnavailableError, VLMError
from drake_twin.vlm.protocol import VLMConfig, encode_png

__all__ = ["OpenAIChatClient"]

log = logging.getLogger(__name__)

_QUOTE_CHARS = 300
_HOSTS_NEEDING_KEY = ("api.openai.com",)


def _is_loopback(host: str | None) -> bool:
    if host is None or host == "localhost":
        return host == "localhost"
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class OpenAIChatClient:
    """A :class:`~drake_twin.vlm.protocol.VLM` backed by an OpenAI-compatible server.

    ``environ`` is where the key variable is looked up (default ``os.environ``)."""

    def __init__(self, config: VLMConfig, *, environ: Mapping[str, str] | None = None):
        self.config = config
        self.url = config.base_url.rstrip("/") + "/chat/completions"
        env = os.environ if environ is None else environ
        self._key_env = config.api_key_env or None
        self._api_key = env.get(self._key_env) or None if self._key_env else None
        host = urllib.parse.urlsplit(config.base_url).hostname
        if self._api_key is None and host in _HOSTS_NEEDING_KEY:
            raise AdapterUnavailableError(
                f"the VLM server {config.base_url} needs an API key: set the environment variable "
                f"{self._key_env or 'OPENAI_API_KEY'} (vlm.api_key_env names it)"
            )
        # loopback servers (vLLM, Ollama, tests) must not be sent through an HTTP proxy
        handlers = [urllib.request.ProxyHandler({})] if _is_loopback(host) else []
        self._opener = urllib.request.build_opener(*handlers)

    def __repr__(self) -> str:  # never shows the key
        return f"OpenAIChatClient(url={self.url!r}, model={self.config.model!r}, key_env={self._key_env!r})"

    def request_body(self, prompt: str, images: Sequence[np.ndarray] = (), *, schema: dict | None = None) -> dict:
        """The JSON body :meth:`ask` posts (exposed for inspection and tests)."""
        content: list[dict] = [{"type": "text", "text": prompt}]
        for image in images:
            b64 = base64.b64encode(encode_png(image)).decode("ascii")
            content.append({"type": "image_url", "image_url": {"url": f"data:image/png;base64,{b64}"}})
        body = {
            "model": self.config.model,
            "messages": [{"role": "user", "content": content}],
            "temperature": self.config.temperature,
            "max_tokens": self.config.max_tokens,
        }
        if schema is not None:
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": str(schema.get("title", "answer")), "schema": schema, "strict": True},
            }
        return body

    def ask(self, prompt: str, images: Sequence[np.ndarray] = (), *, schema: dict | None = None) -> str:
        """The assistant message text for ``prompt`` about ``images``."""
        data = json.dumps(self.request_body(prompt, images, schema=schema)).encode("utf-8")
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if self._api_key:
            headers["Authorization"] = f"Bearer {self._api_key}"
        attempts = self.config.max_retries + 1
        for attempt in range(attempts):
            log.debug("POST %s (model %s, %d image(s), attempt %d/%d)", self.url, self.config.model,
                      len(images), attempt + 1, attempts)
            try:
                request = urllib.request.Request(self.url, data=data, headers=headers, method="POST")
                with self._opener.open(request, timeout=self.config.timeout_s) as response:
                    return self._content(response.read())
            except urllib.error.HTTPError as exc:
                try:
                    body = self._redact(exc.read().decode("utf-8", "replace")) if exc.fp is not None else ""
                except (OSError, http.client.HTTPException):
                    body = ""
                retry_after = exc.headers.get("Retry-After") if exc.headers else None
                exc.close()
                if exc.code != 429 and exc.code < 500:
                    raise self._http_error(exc.code, body) from None
                reason = f"HTTP {exc.code}: {body[:_QUOTE_CHARS]}"
                wait = self._backoff(attempt, retry_after)
            except (TimeoutError, socket.timeout) as exc:
                reason, wait = f"no answer within timeout_s={self.config.timeout_s} s ({exc})", self._backoff(attempt)
            except (urllib.error.URLError, ConnectionError, http.client.HTTPException, OSError) as exc:
                detail = getattr(exc, "reason", exc)
                if isinstance(detail, (TimeoutError, socket.timeout)):
                    reason = f"no answer within timeout_s={self.config.timeout_s} s"
                else:
                    reason = f"connection failed ({self._redact(str(detail))})"
                wait = self._backoff(attempt)
            if attempt + 1 < attempts:
                log.warning("VLM server %s: %s; retrying in %.2f s", self.url, reason, wait)
                time.sleep(wait)
        raise VLMError(
            f"VLM server {self.url} failed after {attempts} attempt(s): {reason}. "
            "Check vlm.base_url, that the server is running, vlm.timeout_s and vlm.max_retries"
        )

    def _backoff(self, attempt: int, retry_after: str | None = None) -> float:
        wait = self.config.retry_backoff_s * 2.0**attempt
        if retry_after:
            try:
                wait = max(wait, float(retry_after))
            except ValueError:
                pass
        return min(wait, self.config.max_backoff_s)

    def _redact(self, text: str) -> str:
        return text.replace(self._api_key, "***") if self._api_key else text

    def _http_error(self, status: int, body: str) -> VLMError:
        quoted = body[:_QUOTE_CHARS]
        if status in (401, 403):
            if self._api_key is None:
                hint = (f"the environment variable {self._key_env} is not set; set it to the server's API key"
                        if self._key_env else "vlm.api_key_env is empty; name the environment variable holding the key")
            else:
                hint = f"the key in the environment variable {self._key_env} was rejected"
            return VLMError(f"VLM server {self.url} refused the request (HTTP {status}): {hint}. Server said: {quoted}")
        if status == 404:
            return VLMError(f"VLM server {self.url} answered HTTP 404: check vlm.base_url (it should end in /v1) "
                            f"and vlm.model={self.config.model!r}. Server said: {quoted}")
        return VLMError(f"VLM server {self.url} rejected the request (HTTP {status}); check vlm.model "
                        f"and the request options. Server said: {quoted}")

    def _content(self, raw: bytes) -> str:
        text = self._redact(raw.decode("utf-8", "replace"))
        quoted = text[:_QUOTE_CHARS]
        try:
            payload = json.loads(text)
        except json.JSONDecodeError:
            raise VLMError(f"VLM server {self.url} answered with invalid JSON: {quoted!r}") from None
        choices = payload.get("choices") if isinstance(payload, dict) else None
        if not choices or not isinstance(choices, list) or not isinstance(choices[0], dict):
            raise VLMError(f"VLM server {self.url} answered without 'choices': {quoted!r}")
        message = choices[0].get("message") or {}
        content = message.get("content") if isinstance(message, dict) else None
        if isinstance(content, list):  # some servers return content parts
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not isinstance(content, str) or not content.strip():
            refusal = message.get("refusal") if isinstance(message, dict) else None
            why = f"it refused: {refusal!r}" if refusal else f"no message content: {quoted!r}"
            raise VLMError(f"VLM server {self.url} answered with {why}")
        return content
