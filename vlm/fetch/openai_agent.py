"""An OpenAI-compatible chat server as the Fetch agent (vLLM, LMDeploy, SGLang, llama.cpp's
server, a hosted API; `--agent openai:URL[,model=NAME][,template=FILE][,timeout=S]`).

URL is the API base, e.g. `http://127.0.0.1:8000/v1`. One decision is one request, with the
standard library's urllib (no client package):

    POST {URL}/chat/completions
    Content-Type: application/json
    Authorization: Bearer $API_KEY_ENV          (only when that variable is set and not empty)
    {"model": NAME, "temperature": 0, "max_tokens": N,
     "messages": [{"role": "user", "content": [
         {"type": "text", "text": "...Image-1:"},
         {"type": "image_url", "image_url": {"url": "data:image/png;base64,..."}},
         ...                                    (nine images, in prompt order, and the text
     ]}]}                                        pieces between them; vlm/fetch/prompt.py)

and the reply is `choices[0].message.content` (a string; a list of text parts is joined).
Without a model name, `GET {URL}/models` is asked once, at construction, and the first id in
`data` is used; when that fails the constructor raises a one-line UserError naming the URL.

A failed request (HTTP error status, timeout, connection refused, a body that is not JSON or
has no `choices[0].message.content`) logs a warning and raises `OpenAiError`, one line naming
the URL; the agent system (systems/fetch/agent.py) turns it into an invalid reply, which goes
into the history as a wrong decision. `name` is `openai:URL,model=NAME`.
"""
from __future__ import annotations

import base64
import io
import json
import logging
import os
import socket
import urllib.error
import urllib.request
from typing import NoReturn

from common.errors import UserError
from vlm.fetch.observation import Observation
from vlm.fetch.prompt import DEFAULT_IMAGE_SIZE, PromptBuilder

log = logging.getLogger(__name__)

# How much of an error body goes into the message [characters].
BODY_EXCERPT = 160


class OpenAiError(RuntimeError):
    """A failed request to the server; one line naming the URL."""


def _one_line(text: str, n: int = BODY_EXCERPT) -> str:
    s = " ".join(str(text).split())
    return s if len(s) <= n else s[:n] + "..."


def png_data_url(image) -> str:
    """A PIL image as a `data:image/png;base64,...` URL."""
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def message_content(segments) -> list[dict]:
    """Prompt segments [("text", str) | ("image", PIL image)] -> OpenAI content parts."""
    parts = []
    for kind, value in segments:
        if kind == "image":
            parts.append({"type": "image_url", "image_url": {"url": png_data_url(value)}})
        else:
            parts.append({"type": "text", "text": value})
    return parts


class OpenAiAgent:
    """A chat-completions server answering OWMM-Agent prompts (a Policy)."""

    def __init__(self, *, url: str, model: str | None = None, template: str | None = None,
                 timeout: float = 120.0, max_tokens: int = 1024, api_key_env: str = "OPENAI_API_KEY",
                 image_size: int = DEFAULT_IMAGE_SIZE):
        self.url = str(url).strip().rstrip("/")
        if not self.url.startswith(("http://", "https://")):
            raise UserError(f"openai: the server URL must start with http:// or https:// (got {url!r})")
        self.timeout = float(timeout)
        self.max_tokens = int(max_tokens)
        self.api_key_env = str(api_key_env or "OPENAI_API_KEY")
        self.prompts = PromptBuilder(template=template, image_size=image_size)
        self.model = model or self._discover_model()
        self.name = f"openai:{self.url},model={self.model}"

    # -- HTTP ------------------------------------------------------------------------------
    def _headers(self) -> dict:
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        key = os.environ.get(self.api_key_env, "")
        if key:
            headers["Authorization"] = f"Bearer {key}"
        return headers

    def _request(self, method: str, endpoint: str, payload: dict | None = None):
        """The JSON body of one request; OpenAiError (logged) on any failure."""
        where = f"{self.url}{endpoint}"
        data = None if payload is None else json.dumps(payload).encode("utf-8")
        req = urllib.request.Request(where, data=data, method=method, headers=self._headers())
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as resp:
                body = resp.read()
        except urllib.error.HTTPError as e:
            try:
                detail = e.read().decode("utf-8", "replace")
            except Exception:  # noqa: BLE001 - the status alone is enough
                detail = ""
            reason = f"HTTP {e.code} {e.reason}" + (f": {_one_line(detail)}" if detail.strip() else "")
            self._fail(where, reason)
        except urllib.error.URLError as e:
            r = e.reason
            timeout = isinstance(r, (socket.timeout, TimeoutError))
            self._fail(where, f"timed out after {self.timeout:g} s" if timeout else _one_line(r))
        except (socket.timeout, TimeoutError):
            self._fail(where, f"timed out after {self.timeout:g} s")
        except (OSError, ValueError) as e:  # connection reset, bad status line, ...
            self._fail(where, _one_line(f"{type(e).__name__}: {e}"))
        try:
            return json.loads(body)
        except (ValueError, UnicodeDecodeError):
            self._fail(where, f"the reply is not JSON ({_one_line(body.decode('utf-8', 'replace'), 60)!r})")

    def _fail(self, where: str, reason: str) -> NoReturn:
        message = f"{where}: {reason}"
        log.warning("openai agent: %s", message)
        raise OpenAiError(message)

    def _discover_model(self) -> str:
        try:
            body = self._request("GET", "/models")
        except OpenAiError as e:
            raise UserError(f"openai: cannot ask the server for its models (give model=NAME): {e}") from None
        data = body.get("data") if isinstance(body, dict) else None
        ids = [m.get("id") for m in data if isinstance(m, dict)] if isinstance(data, list) else []
        ids = [i for i in ids if isinstance(i, str) and i]
        if not ids:
            raise UserError(f"openai: {self.url}/models lists no model (give model=NAME)")
        return ids[0]

    # -- one decision ----------------------------------------------------------------------
    def payload(self, observation: Observation) -> dict:
        """The chat-completions request body for one decision."""
        prompt = self.prompts.build(observation)
        return {"model": self.model, "temperature": 0, "max_tokens": self.max_tokens,
                "messages": [{"role": "user", "content": message_content(prompt.segments())}]}

    def decide(self, observation: Observation) -> str:
        body = self._request("POST", "/chat/completions", self.payload(observation))
        where = f"{self.url}/chat/completions"
        try:
            content = body["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError):
            self._fail(where, f"the reply has no choices[0].message.content ({_one_line(json.dumps(body), 80)})")
        if isinstance(content, list):  # content parts
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not isinstance(content, str):
            self._fail(where, f"choices[0].message.content is {type(content).__name__}, not text")
        return content
