"""An OpenAI-compatible chat server as the Fetch agent (vLLM, LMDeploy, SGLang, llama.cpp's
server, a hosted API; `--agent openai:URL[,model=NAME][,template=FILE][,timeout=S]
[,attempts=N][,backoff=S][,max_backoff=S][,deadline=S][,jitter_seed=N]`).

URL is the API base, e.g. `http://127.0.0.1:8000/v1`. One decision is one call, through
common/http_retry.JsonClient (httpx2, bounded retries):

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

A busy or unreachable server (HTTP 408, 429, 5xx; connection refused or reset; a timeout) is
asked again: at most `attempts` tries (default 6) within `deadline` seconds (default 300),
waiting the server's Retry-After or an exponential backoff from `backoff` (1 s) up to
`max_backoff` (30 s) with seeded jitter (`jitter_seed`; common/http_retry.py). `timeout`
(120 s) bounds one try. When the retries run out, `decide` raises
common.http_retry.ServerUnavailable: the agent system (systems/fetch/agent.py) ends the episode
as `agent unavailable` (vlm/fetch/actions.Outcome.AGENT_UNAVAILABLE), which no metric counts as
a wrong decision. A server that answers but not usefully (another HTTP error status, a body
that is not JSON or has no `choices[0].message.content`) logs a warning and raises
`OpenAiError`, one line naming the URL; the agent system turns it into an invalid reply, which
goes into the history as a wrong decision. `name` is `openai:URL,model=NAME`.
"""
from __future__ import annotations

import base64
import io
import json
import logging
import os
import time
from typing import NoReturn

from common.errors import UserError
from common.http_retry import HttpFailure, JsonClient, RetryPolicy, ServerUnavailable, one_line
from vlm.fetch.observation import Observation
from vlm.fetch.prompt import DEFAULT_IMAGE_SIZE, PromptBuilder

log = logging.getLogger(__name__)


class OpenAiError(RuntimeError):
    """The server answered, but not with a usable reply; one line naming the URL."""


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
    """A chat-completions server answering OWMM-Agent prompts (a Policy). `retry`: the retry
    limits (common/http_retry.RetryPolicy); `sleep` and `clock` replace time.sleep and
    time.monotonic in the retry loop (tests)."""

    def __init__(self, *, url: str, model: str | None = None, template: str | None = None,
                 timeout: float = 120.0, max_tokens: int = 1024, api_key_env: str = "OPENAI_API_KEY",
                 image_size: int = DEFAULT_IMAGE_SIZE, retry: RetryPolicy | None = None,
                 sleep=time.sleep, clock=time.monotonic):
        self.url = str(url).strip().rstrip("/")
        if not self.url.startswith(("http://", "https://")):
            raise UserError(f"openai: the server URL must start with http:// or https:// (got {url!r})")
        self.timeout = float(timeout)
        self.max_tokens = int(max_tokens)
        self.api_key_env = str(api_key_env or "OPENAI_API_KEY")
        self.retry = (retry or RetryPolicy()).check("openai agent")
        self.client = JsonClient(self.url, retry=self.retry, timeout=self.timeout, headers=self._headers,
                                 sleep=sleep, clock=clock)
        self.prompts = PromptBuilder(template=template, image_size=image_size)
        self.model = model or self._discover_model()
        self.name = f"openai:{self.url},model={self.model}"

    # -- HTTP ------------------------------------------------------------------------------
    def _headers(self) -> dict:
        key = os.environ.get(self.api_key_env, "")
        return {"Authorization": f"Bearer {key}"} if key else {}

    def _request(self, method: str, endpoint: str, payload: dict | None = None):
        """The JSON body of one call; OpenAiError (logged) when the server answered unusably,
        ServerUnavailable (logged by the client) when it did not answer within the retries."""
        try:
            return self.client.request(method, endpoint, payload)
        except HttpFailure as e:
            self._fail(str(e))

    def _fail(self, message: str) -> NoReturn:
        log.warning("openai agent: %s", message)
        raise OpenAiError(message)

    def _discover_model(self) -> str:
        try:
            body = self._request("GET", "/models")
        except (OpenAiError, ServerUnavailable) as e:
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
            self._fail(f"{where}: the reply has no choices[0].message.content ({one_line(json.dumps(body), 80)})")
        if isinstance(content, list):  # content parts
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not isinstance(content, str):
            self._fail(f"{where}: choices[0].message.content is {type(content).__name__}, not text")
        return content
