"""JSON over HTTP with bounded retries, for anything that asks a server for a decision (the
Fetch agent's `openai:` backend, vlm/fetch/openai_agent.py). The transport is httpx2 (the
maintained httpx fork the venv already has through huggingface_hub), one connection pool per
client, one TLS context per process.

One call (`JsonClient.request`) is at most `RetryPolicy.attempts` tries within
`RetryPolicy.deadline` seconds:

- retried: HTTP 408, 429 and 5xx, and a failure of the connection (refused, reset, closed by
  the server without a response, a connect / read / write timeout);
- not retried (`HttpFailure`): any other status >= 400 and a 2xx body that is not JSON: the
  server is up and answered, and asking again would get the same answer;
- the wait before the next try is the server's `Retry-After` (seconds or an HTTP date) when
  it sends one (also above `max_backoff`), else the backoff
  min(max_backoff, backoff * 2**(k - 1)) after the k-th try, times a jitter factor uniform in
  [0.5, 1) from random.Random(jitter_seed): deterministic given a seed; without one each
  client draws its own seed, so clients sharing a server do not retry in lockstep;
- each try's timeout is min(timeout, the time left to the deadline), and a wait that would
  end past the deadline is not started;
- when the tries or the deadline run out: `ServerUnavailable`, one line with the URL, the
  number of tries, the time spent and the last failure.

`sleep` and `clock` (monotonic seconds) are injectable: tests record the waits instead of
waiting.
"""
from __future__ import annotations

import email.utils
import functools
import json
import logging
import random
import time
from dataclasses import dataclass
from datetime import datetime, timezone

import httpx2

from common.validation import error, integer, number

log = logging.getLogger(__name__)

# How much of an error body goes into a message [characters].
BODY_EXCERPT = 160
# Statuses that mean "try again later" besides 5xx.
RETRY_STATUSES = frozenset({408, 429})
# Connection failures that are this client's own fault: asking again changes nothing.
_NOT_RETRIED = (httpx2.UnsupportedProtocol, httpx2.LocalProtocolError)
SEED_MAX = 2**32 - 1


class HttpFailure(RuntimeError):
    """The server answered, but not with usable JSON (an HTTP error status other than 408,
    429 and 5xx, or a body that is not JSON); one line naming the URL."""


class ServerUnavailable(RuntimeError):
    """The server did not answer usefully within the retry limits; one line naming the URL,
    the tries, the time spent and the last failure."""

    def __init__(self, message: str, *, attempts: int, seconds: float):
        super().__init__(message)
        self.attempts, self.seconds = attempts, seconds


@functools.cache
def _tls_context():
    """httpx2's default verifying TLS context, made once per process (loading the CA store
    takes ~0.1 s, which every new client would pay again)."""
    return httpx2.create_ssl_context()


def one_line(text, n: int = BODY_EXCERPT) -> str:
    s = " ".join(str(text).split())
    return s if len(s) <= n else s[:n] + "..."


@dataclass(frozen=True)
class RetryPolicy:
    """The limits of one call: `attempts` tries in all (1: no retry), `backoff` the first
    wait and `max_backoff` the longest one before jitter [s], `deadline` the whole call's
    time limit, waits included [s]; `jitter_seed` seeds the jitter (None: a fresh seed)."""

    attempts: int = 6
    backoff: float = 1.0
    max_backoff: float = 30.0
    deadline: float = 300.0
    jitter_seed: int | None = None

    def check(self, where: str) -> RetryPolicy:
        """self; a one-line UserError "WHERE: FIELD: ..." for a value out of range."""
        integer(self.attempts, file=where, field="attempts", lo=1, hi=100)
        number(self.backoff, file=where, field="backoff", lo=0.0, hi=3600.0, unit="s")
        number(self.max_backoff, file=where, field="max_backoff", lo=0.0, hi=3600.0, unit="s")
        if self.max_backoff < self.backoff:
            raise error(where, "max_backoff", f"{self.max_backoff:g} s is below backoff ({self.backoff:g} s)")
        number(self.deadline, file=where, field="deadline", lo=0.0, lo_open=True, hi=86400.0, unit="s")
        if self.jitter_seed is not None:
            integer(self.jitter_seed, file=where, field="jitter_seed", lo=0, hi=SEED_MAX)
        return self

    def delay(self, attempt: int, rng: random.Random) -> float:
        """The backoff after try `attempt` (1-based), jitter applied."""
        return min(self.max_backoff, self.backoff * 2.0 ** (attempt - 1)) * (0.5 + 0.5 * rng.random())


def retry_after(value: str | None, now: float | None = None) -> float | None:
    """A `Retry-After` header's wait [s]: delay-seconds, or an HTTP date minus `now` (Unix
    time; default the clock), never negative; None when absent or unreadable."""
    if value is None or not str(value).strip():
        return None
    text = str(value).strip()
    try:
        seconds = float(text)
    except ValueError:
        try:
            when = email.utils.parsedate_to_datetime(text)
        except (TypeError, ValueError, IndexError):
            return None
        if when.tzinfo is None:  # an HTTP date is GMT
            when = when.replace(tzinfo=timezone.utc)
        now = time.time() if now is None else now
        return max(0.0, (when - datetime.fromtimestamp(now, timezone.utc)).total_seconds())
    return max(0.0, seconds) if seconds == seconds and seconds != float("inf") else None


class JsonClient:
    """JSON requests to one server (`base_url`), retried under `retry` (module docstring).
    `headers()` gives each request's headers (read per call, so a key set later is used);
    `timeout` bounds one try [s]."""

    def __init__(self, base_url: str, *, retry: RetryPolicy | None = None, timeout: float = 120.0,
                 headers=None, sleep=time.sleep, clock=time.monotonic, rng: random.Random | None = None,
                 transport: httpx2.BaseTransport | None = None):
        self.base_url = str(base_url).rstrip("/")
        self.retry = retry or RetryPolicy()
        self.timeout = float(timeout)
        self._headers = headers or (lambda: {})
        self._sleep, self._clock = sleep, clock
        self._rng = rng or random.Random(self.retry.jitter_seed)
        self._client = httpx2.Client(verify=_tls_context(), transport=transport)
        # Each try of the last call: (what happened, the wait after it [s] or None).
        self.last_tries: list[tuple[str, float | None]] = []

    def close(self) -> None:
        self._client.close()

    def request(self, method: str, endpoint: str, payload: dict | None = None):
        """The JSON body of the answer; HttpFailure or ServerUnavailable (both one line,
        naming the URL)."""
        where = f"{self.base_url}{endpoint}"
        content = None if payload is None else json.dumps(payload).encode("utf-8")
        policy, start = self.retry, self._clock()
        self.last_tries = []
        for attempt in range(1, policy.attempts + 1):
            left = policy.deadline - (self._clock() - start)
            timeout = max(1e-3, min(self.timeout, left))
            failure, value = self._try(method, where, content, timeout)
            if failure is None:
                self.last_tries.append(("ok", None))
                return value
            if attempt == policy.attempts:
                self.last_tries.append((failure, None))
                break
            delay = value if value is not None else policy.delay(attempt, self._rng)
            if self._clock() - start + delay >= policy.deadline:
                self.last_tries.append((failure, None))
                failure += f" (the next try, in {delay:.1f} s, would pass the {policy.deadline:g} s deadline)"
                break
            self.last_tries.append((failure, delay))
            log.info("%s: %s; try %d of %d in %.1f s", where, failure, attempt + 1, policy.attempts, delay)
            self._sleep(delay)
        spent = self._clock() - start
        tries = len(self.last_tries)
        message = f"{where}: no answer after {tries} {'try' if tries == 1 else 'tries'} in {spent:.1f} s: {failure}"
        log.warning("%s", message)
        raise ServerUnavailable(message, attempts=tries, seconds=spent)

    def _try(self, method: str, where: str, content: bytes | None, timeout: float):
        """(None, the JSON body) on success; (the failure, its Retry-After wait or None) for
        a failure worth retrying; HttpFailure for one that is not."""
        headers = {"Accept": "application/json", **self._headers()}
        if content is not None:
            headers["Content-Type"] = "application/json"
        try:
            resp = self._client.request(method, where, content=content, headers=headers,
                                        timeout=httpx2.Timeout(timeout))
        except _NOT_RETRIED as e:
            raise HttpFailure(f"{where}: {one_line(f'{type(e).__name__}: {e}')}") from None
        except httpx2.TimeoutException:
            return f"timed out after {timeout:g} s", None
        except httpx2.TransportError as e:  # refused, reset, closed without a response, ...
            return one_line(f"{type(e).__name__}: {e}" if str(e) else type(e).__name__), None
        status = resp.status_code
        if status >= 400:
            detail = one_line(resp.text) if resp.content.strip() else ""
            reason = f"HTTP {status} {resp.reason_phrase}".rstrip() + (f": {detail}" if detail else "")
            if status in RETRY_STATUSES or 500 <= status <= 599:
                return reason, retry_after(resp.headers.get("Retry-After"))
            raise HttpFailure(f"{where}: {reason}")
        try:
            return None, json.loads(resp.content)
        except (ValueError, UnicodeDecodeError):
            raise HttpFailure(f"{where}: the reply is not JSON ({one_line(resp.text, 60)!r})") from None
