"""A Fetch agent whose server is busy (common/http_retry.py, vlm/fetch/openai_agent.py): a
scripted http.server on 127.0.0.1 answers 429 (with Retry-After), 503 or drops the
connection before a good reply, and the decision still comes back right after the expected
tries and waits (an injected sleep records them); a server that never recovers ends the
decision, and the episode, as agent unavailable within the deadline, which no metric counts as
a wrong decision."""
from __future__ import annotations

import email.utils
import json
import random
import socket
import struct
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from common.errors import UserError
from common.http_retry import HttpFailure, JsonClient, RetryPolicy, ServerUnavailable, retry_after
from vlm.fetch.actions import NO_REPLY, ActionResult, Outcome, history_line, read_line
from vlm.fetch.observation import FrameView, make_observation

CANNED = json.dumps({"reasoning": "The mug is in frame 3.", "action": "search_scene_frame",
                     "action_information": 3, "summarization": "Going to frame 3."})
COMPLETION = json.dumps({"choices": [{"index": 0, "message": {"role": "assistant", "content": CANNED}}]}).encode()


class _Quiet(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address):  # a dropped or reset connection
        pass


class ScriptedServer:
    """Answers the n-th POST with script[n] (the last entry repeats): "ok", "503",
    ("429", RETRY_AFTER) (RETRY_AFTER: the header's text, None for none), "drop" (closes the
    connection without a response), "reset" (closes it with a TCP reset), "400"."""

    def __init__(self, *script):
        self.script, self.posts = list(script), []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def _send(self, code, body=b"{}", headers=()):
                self.send_response(code)
                for k, v in headers:
                    self.send_header(k, v)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_POST(self):
                json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                n = len(server.posts)
                server.posts.append(time.monotonic())
                step = server.script[min(n, len(server.script) - 1)]
                kind, arg = step if isinstance(step, tuple) else (step, None)
                if kind == "ok":
                    self._send(200, COMPLETION)
                elif kind == "429":
                    self._send(429, b'{"error": "busy"}', [("Retry-After", arg)] if arg is not None else [])
                elif kind in ("503", "400"):
                    self._send(int(kind), b'{"error": "no"}')
                elif kind == "reset":
                    self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                    self.connection.close()
                    self.close_connection = True
                else:  # drop: nothing is sent, the connection closes
                    self.close_connection = True

        self.httpd = _Quiet(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True).start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def scripted():
    servers = []

    def make(*script):
        servers.append(ScriptedServer(*script))
        return servers[-1]

    yield make
    for s in servers:
        s.close()


class FakeTime:
    """An injected sleep that records each wait and advances an injected clock by it."""

    def __init__(self):
        self.now, self.waits = 0.0, []

    def sleep(self, seconds):
        self.waits.append(seconds)
        self.now += seconds

    def clock(self):
        return self.now


def observation():
    grey = lambda g: np.full((12, 16, 3), g, np.uint8)  # noqa: E731
    return make_observation(step=1, instruction="Move the mug to the shelf.",
                            frames=[FrameView(index=k, rgb=grey(10 * k)) for k in range(1, 9)], rgb=grey(200),
                            depth=np.full((12, 16), 1.5, np.float32), outcomes=(), summaries=())


def agent(url, t: FakeTime, **retry):
    from vlm.fetch.openai_agent import OpenAiAgent

    policy = RetryPolicy(**{"attempts": 6, "backoff": 1.0, "max_backoff": 8.0, "deadline": 120.0, "jitter_seed": 7,
                            **retry})
    return OpenAiAgent(url=url, model="m", timeout=5.0, image_size=16, retry=policy, sleep=t.sleep, clock=t.clock)


# -- a server that recovers --------------------------------------------------------------------
@pytest.mark.parametrize("drop", ["drop", "reset"])
def test_a_busy_server_is_asked_again_until_it_answers_and_its_retry_after_is_honoured(scripted, drop):
    server = scripted(("429", "2"), "503", drop, "ok")
    t = FakeTime()
    a = agent(server.url, t)
    assert a.decide(observation()) == CANNED
    assert len(server.posts) == 4
    rng = random.Random(7)  # the jitter of the backoff waits after tries 2 and 3 (the first had Retry-After)
    assert t.waits == [2.0, pytest.approx(a.retry.delay(2, rng)), pytest.approx(a.retry.delay(3, rng))]
    assert 1.0 <= t.waits[1] < 2.0 and 2.0 <= t.waits[2] < 4.0
    tries = [what for what, _ in a.client.last_tries]
    assert tries[0].startswith("HTTP 429") and tries[1].startswith("HTTP 503") and tries[3] == "ok"


def test_retry_after_as_an_http_date_is_waited_for(scripted):
    when = email.utils.formatdate(time.time() + 30, usegmt=True)
    server = scripted(("429", when), "ok")
    t = FakeTime()
    assert agent(server.url, t).decide(observation()) == CANNED
    (wait,) = t.waits
    assert 28.0 <= wait <= 30.0


def test_retry_after_reads_seconds_and_http_dates_and_ignores_the_rest():
    now = 1_700_000_000.0
    assert retry_after("3") == 3.0 and retry_after(" 0.5 ") == 0.5 and retry_after("-4") == 0.0
    assert retry_after(email.utils.formatdate(now + 12, usegmt=True), now=now) == pytest.approx(12.0)
    assert retry_after(email.utils.formatdate(now - 60, usegmt=True), now=now) == 0.0  # already past
    for text in (None, "", "soon", "nan", "inf"):
        assert retry_after(text) is None


def test_without_retry_after_the_backoff_doubles_up_to_its_maximum_with_seeded_jitter():
    p = RetryPolicy(backoff=1.0, max_backoff=4.0)
    waits = [p.delay(k, random.Random(3)) for k in range(1, 6)]
    assert [w / min(4.0, 2.0 ** (k - 1)) for k, w in enumerate(waits, 1)] == pytest.approx([waits[0]] * 5)
    assert 0.5 <= waits[0] < 1.0 and waits[-1] < 4.0
    same = lambda seed: [p.delay(k, rng) for rng in [random.Random(seed)] for k in range(1, 6)]  # noqa: E731
    assert same(11) == same(11) and same(11) != same(12)


def test_an_answer_that_asking_again_would_not_change_is_not_retried(scripted):
    server = scripted("400")
    client = JsonClient(server.url, retry=RetryPolicy(jitter_seed=0), sleep=FakeTime().sleep)
    with pytest.raises(HttpFailure, match="HTTP 400") as e:
        client.request("POST", "/chat/completions", {"x": 1})
    assert len(server.posts) == 1 and str(e.value).startswith(f"{server.url}/chat/completions: ")


# -- a server that never recovers ------------------------------------------------------------------
def test_a_server_that_never_recovers_is_unavailable_after_the_last_try(scripted):
    server = scripted("503")
    t = FakeTime()
    with pytest.raises(ServerUnavailable, match=r"no answer after 3 tries .*HTTP 503") as e:
        agent(server.url, t, attempts=3).decide(observation())
    assert len(server.posts) == 3 and len(t.waits) == 2 and e.value.attempts == 3
    assert "\n" not in str(e.value) and str(e.value).startswith(f"{server.url}/chat/completions: ")


def test_a_server_that_never_recovers_is_unavailable_within_the_deadline(scripted):
    server = scripted(("429", "4"))
    t = FakeTime()
    with pytest.raises(ServerUnavailable, match="would pass the 10 s deadline"):
        agent(server.url, t, attempts=100, deadline=10.0).decide(observation())
    assert t.waits == [4.0, 4.0] and len(server.posts) == 3  # a third wait would end at 12 s
    # The same on the real clock: a refusing port, real waits, a 0.3 s deadline.
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    url = f"http://127.0.0.1:{sock.getsockname()[1]}/v1"
    sock.close()
    client = JsonClient(url, retry=RetryPolicy(attempts=100, backoff=0.05, max_backoff=0.1, deadline=0.3))
    t0 = time.monotonic()
    with pytest.raises(ServerUnavailable, match="refused") as e:
        client.request("POST", "/chat/completions", {})
    assert time.monotonic() - t0 < 0.3 + 0.5 and 2 <= e.value.attempts < 100


def test_a_hung_server_is_given_no_more_than_the_deadline(scripted):
    """Each try's timeout is cut to the time left (a server that accepts and never answers)."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(8)  # accepts (in the kernel), never answers
    try:
        url = f"http://127.0.0.1:{sock.getsockname()[1]}/v1"
        client = JsonClient(url, timeout=60.0, retry=RetryPolicy(attempts=5, backoff=0.0, max_backoff=0.0,
                                                                  deadline=0.4))
        t0 = time.monotonic()
        with pytest.raises(ServerUnavailable, match="timed out"):
            client.request("POST", "/chat/completions", {})
        assert time.monotonic() - t0 < 0.4 + 0.5
    finally:
        sock.close()


# -- the options -------------------------------------------------------------------------------------
def test_the_retry_options_of_the_agent_spec_reach_the_client(scripted):
    from vlm.fetch.agents import make_policy

    server = scripted("ok")
    a = make_policy(f"openai:{server.url},model=m,attempts=2,backoff=0.5,max_backoff=1.5,deadline=9,jitter_seed=4")
    assert a.retry == RetryPolicy(attempts=2, backoff=0.5, max_backoff=1.5, deadline=9.0, jitter_seed=4)
    assert a.client.retry is a.retry and a.client.timeout == 120.0
    assert make_policy(f"openai:{server.url},model=m").retry == RetryPolicy()


@pytest.mark.parametrize("option, field", [
    ("attempts=0", "attempts"), ("attempts=two", "attempts"), ("backoff=-1", "backoff"),
    ("max_backoff=0.5", "max_backoff"), ("deadline=0", "deadline"), ("jitter_seed=-1", "jitter_seed"),
    ("retries=3", "retries"),
])
def test_a_bad_retry_option_is_a_one_line_error_naming_it(option, field):
    from vlm.fetch.agents import make_policy

    with pytest.raises(UserError) as e:
        make_policy(f"openai:http://127.0.0.1:9/v1,model=m,{option}")
    assert field in str(e.value) and "\n" not in str(e.value)


def test_a_bad_retry_policy_in_the_constructor_is_a_one_line_error_naming_the_field():
    from vlm.fetch.openai_agent import OpenAiAgent

    for bad, field in ((RetryPolicy(attempts=0), "attempts"), (RetryPolicy(deadline=-1.0), "deadline"),
                       (RetryPolicy(backoff=5.0, max_backoff=2.0), "max_backoff")):
        with pytest.raises(UserError, match=f"openai agent: {field}: "):
            OpenAiAgent(url="http://127.0.0.1:9/v1", model="m", retry=bad)


# -- agent unavailable: the outcome, the episode, the metrics ------------------------------------------
def test_no_reply_is_its_own_outcome_in_the_history_and_reads_back():
    r = ActionResult.unavailable("http://h/v1/chat/completions: no answer after 6 tries in 31.0 s: HTTP 503")
    line = history_line(4, NO_REPLY, r)
    assert line == "Step 4: no reply -> agent unavailable: http://h/v1/chat/completions: no answer after 6 tries " \
                   "in 31.0 s: HTTP 503"
    assert read_line(line) == r and r.action == "unavailable" and r.failed
    assert r.holding_after(True) and r.reference_after(3) == 3  # nothing moved
    assert read_line("Step 4: no reply -> the robot danced") is None
    assert Outcome.AGENT_UNAVAILABLE not in (Outcome.INVALID_REPLY, Outcome.NOTHING_TO_PARSE)


def test_an_episode_whose_server_never_answers_ends_as_agent_unavailable(scripted, tmp_path):
    from diagrams.fetch.run import run_episode
    from scenarios.fetch.homes import single_table_episode
    from scenarios.fetch.schema import FetchScenario

    server = scripted("503")
    t = FakeTime()
    sc = FetchScenario(max_steps=5)
    sc.camera.width, sc.camera.height = 64, 48
    s = run_episode(episode=single_table_episode(), scenario=sc, policy=agent(server.url, t, attempts=3),
                    out_dir=tmp_path)
    assert s["agent_unavailable"] and s["done_reason"] == "agent unavailable" and s["status"] == "ok"
    assert not s["success"] and not s["success_strict"] and not s["success_lenient"]
    assert s["decisions"] == 0 and s["steps"] == 0 and s["seconds_per_decision"] is None
    (line,) = s["history"]
    assert line.startswith("Step 1: no reply -> agent unavailable: ") and "HTTP 503" in line
    assert len(server.posts) == 3 and len(t.waits) == 2  # one decision's tries, then no more
    (step,) = [json.loads(x) for x in (tmp_path / "steps.jsonl").read_text().splitlines()]
    assert step["valid"] is False and "HTTP 503" in step["agent_unavailable"] and "error" not in step


def test_the_episode_table_leaves_unavailable_episodes_out_of_every_rate():
    from benchmarks import owmm_episodes

    row = lambda ok, **kw: {"success_strict": ok, "success_lenient": ok, "stages": {"at_object": ok},  # noqa: E731
                            "dead_loop": False, "steps": 4, "decisions": 4, "sim_time": 40.0,
                            "timing": {"wall_time": 20.0, "cpu_time": 20.0, "seconds_per_decision": 0.5}, **kw}
    rows = [row(True), row(False), row(False, agent_unavailable=True, decisions=0, steps=0)]
    md = owmm_episodes.table(rows, "openai:http://h/v1,model=m")
    assert "| episodes | 2 |" in md and "| success (strict) | 1/2 = 50.0 % [" in md
    assert "| agent_unavailable (episodes not scored: the server did not answer) | 1 |" in md
    assert "agent_unavailable" not in owmm_episodes.table(rows[:2])
    assert owmm_episodes.table(rows[2:]).endswith("the server did not answer): 1")


def test_the_step_benchmark_leaves_unanswered_samples_out_of_decision_accuracy(tmp_path, capsys):
    from test_owmm_benchmarks import FakePolicy, _dataset

    from benchmarks import owmm_steps

    class SometimesUnavailable(FakePolicy):
        def decide(self, obs):
            if obs.instruction == "B":  # every sample of episode 1 (the wrong replies) goes unanswered
                raise ServerUnavailable("http://h/v1/chat/completions: no answer", attempts=6, seconds=1.0)
            return super().decide(obs)

    _dataset(tmp_path / "val")
    out = tmp_path / "steps.json"
    assert owmm_steps.main(["--data", str(tmp_path / "val"), "--out", str(out)], policy=SometimesUnavailable()) == 0
    report = json.loads(out.read_text())
    assert report["agent_unavailable"] == 4 and report["metrics"]["all"]["n"] == 4
    assert report["metrics"]["all"]["decision_accuracy"] == 1.0 and report["wrong_decisions"]["n"] == 0
    assert sum(1 for r in report["samples"] if r.get("agent_unavailable")) == 4
    assert "agent_unavailable: 4 samples" in capsys.readouterr().out
