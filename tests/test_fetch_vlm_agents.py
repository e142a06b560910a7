"""The Fetch agent's real VLM backends, offline: the prompt builder (vlm/fetch/prompt.py), a
local transformers checkpoint (vlm/fetch/hf_agent.py: a tiny randomly initialised InternVL,
Qwen2 text model and a word-level tokenizer made with `tokenizers`, built and saved to a
temporary directory) and an OpenAI-compatible server (vlm/fetch/openai_agent.py: an
http.server on 127.0.0.1 that records the request and answers a canned reply), alone and
inside the OwmmAgent LeafSystem."""
import json
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest
from fetch_system_fixtures import advance, out, robot_x
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from common.errors import UserError
from skills.fetch.pose_graph import FrameSpec, PoseGraph, SceneFrame
from skills.fetch.types import DispatchStatus
from systems.fetch.agent import OwmmAgent
from vlm.fetch.observation import FrameView, make_observation
from vlm.fetch.owmm_schema import ParsedAction, ParseError, build_prompt, parse_reply
from vlm.fetch.prompt import (
    NUM_IMAGES,
    PromptBuilder,
    interleave,
    load_template,
    split_prompt,
)

INSTRUCTION = "Move the red mug from the kitchen table to the kitchen shelf."
FRAME_H, FRAME_W = 12, 16
# Frame k is filled with grey level 10 k; the current view with 200.
FRAME_GREYS = [10 * k for k in range(1, 9)]
VIEW_GREY = 200


def frames():
    return [FrameView(index=k, rgb=np.full((FRAME_H, FRAME_W, 3), g, np.uint8))
            for k, g in zip(range(1, 9), FRAME_GREYS)]


def observation(**kw):
    args = dict(step=2, instruction=INSTRUCTION, frames=frames(),
                rgb=np.full((FRAME_H, FRAME_W, 3), VIEW_GREY, np.uint8),
                depth=np.full((FRAME_H, FRAME_W), 1.5, np.float32),
                outcomes=("Step 1: search_scene_frame 3 -> retrieved scene frame 3",),
                summaries=("Looking for the mug in frame 3.",))
    args.update(kw)
    return make_observation(**args)


# -- prompt --------------------------------------------------------------------------------
def test_prompt_has_nine_images_of_image_size_in_frame_order_and_the_default_text():
    obs = observation()
    prompt = PromptBuilder(image_size=40).build(obs)
    assert prompt.text == build_prompt(obs.instruction, obs.history_text())
    assert len(prompt.images) == NUM_IMAGES == 9
    assert all(im.size == (40, 40) and im.mode == "RGB" for im in prompt.images)
    greys = [int(np.asarray(im)[20, 20, 0]) for im in prompt.images]
    assert greys == FRAME_GREYS + [VIEW_GREY]  # Image-1..8 = frames, Image-9 = current view
    assert len(split_prompt(prompt.text)) == 10
    kinds = [k for k, _ in prompt.segments()]
    assert kinds.count("image") == 9 and kinds[0] == "text" and kinds[-1] == "text"


def test_prompt_defaults_to_512_pixel_images():
    assert all(im.size == (512, 512) for im in PromptBuilder().images(observation()))


def test_prompt_neutralises_image_markers_in_the_instruction_and_history():
    obs = observation(instruction="Pick <image> up", summaries=("saw <image> here",))
    text = PromptBuilder().text(obs)
    assert text.count("<image>") == 9 and "Pick [image] up" in text and "saw [image] here" in text


def test_prompt_needs_eight_scene_frames():
    with pytest.raises(ValueError, match="7 scene frames"):
        PromptBuilder().build(observation(frames=frames()[:7]))


def test_interleave_keeps_prompt_order_and_drops_empty_text():
    assert interleave("<image>a<image>", ["I1", "I2"]) == [("image", "I1"), ("text", "a"), ("image", "I2")]
    with pytest.raises(ValueError, match="2 <image> markers for 3 images"):
        interleave("<image>a<image>", [1, 2, 3])


TEMPLATE = ("".join(f"Frame {k}: <image>\n" for k in range(1, 9)) + "Now: <image>\n"
            "Task: {instruction}\nHistory: {history}\n"
            'Reply {"action": {"name": "..."}} and keep {{instruction}} as it is.')


def test_template_file_is_applied(tmp_path):
    path = tmp_path / "owmm.txt"
    path.write_text(TEMPLATE, encoding="utf-8")
    obs = observation()
    prompt = PromptBuilder(template=str(path), image_size=16).build(obs)
    assert prompt.text == ("".join(f"Frame {k}: <image>\n" for k in range(1, 9)) + "Now: <image>\n"
                           f"Task: {INSTRUCTION}\nHistory: {obs.history_text()}\n"
                           'Reply {"action": {"name": "..."}} and keep {instruction} as it is.')
    assert len(prompt.images) == 9


def test_template_without_history_is_accepted_with_a_warning(tmp_path, caplog):
    path = tmp_path / "t.txt"
    path.write_text("<image>" * 9 + "Do: {instruction}", encoding="utf-8")
    with caplog.at_level("WARNING"):
        t = load_template(path)
    assert t.render(instruction="x", history="y") == "<image>" * 9 + "Do: x"
    assert "no {history}" in caplog.text


@pytest.mark.parametrize("text, message", [
    ("<image>" * 9 + "{history}", "no {instruction} placeholder"),
    ("<image>" * 9 + "{instruction} {task}", "unknown placeholder {task}"),
    ("<image>" * 8 + "{instruction}", "has 8 <image> markers, needs exactly 9"),
    ("<image>" * 10 + "{instruction}", "has 10 <image> markers, needs exactly 9"),
    (None, "cannot read the prompt template"),
    (b"\xff\xfe<image>", "cannot read the prompt template"),
])
def test_malformed_template_is_a_one_line_error_naming_the_file(tmp_path, text, message):
    path = tmp_path / "bad_template.txt"
    if isinstance(text, bytes):
        path.write_bytes(text)
    elif text is not None:
        path.write_text(text, encoding="utf-8")
    with pytest.raises(UserError) as e:
        PromptBuilder(template=str(path))
    assert message in str(e.value) and str(path) in str(e.value) and "\n" not in str(e.value)


# -- through the OwmmAgent system ----------------------------------------------------------
def scene_graph() -> PoseGraph:
    spec = FrameSpec(base=(0.0, 0.0, 0.0), head=(0.0, 0.5), torso=0.3, kind="random", look_at=(1.0, 0.0, 0.0))
    return PoseGraph(frames=tuple(
        SceneFrame(index=f.index, spec=spec, X_WC=np.eye(4), rgb=f.rgb,
                   depth=np.full((FRAME_H, FRAME_W), 2.0, np.float32), label=np.zeros((FRAME_H, FRAME_W), np.int32))
        for f in frames()))


def run_owmm_agent(kin, policy):
    """OwmmAgent alone with fixed inputs and eight scene frames; the first action."""
    system = OwmmAgent(policy=policy, instruction=INSTRUCTION, pose_graph=scene_graph(), kinematics=kin,
                       max_steps=3, world_state_size=7, period=0.05)
    context = system.CreateDefaultContext()
    rgb = ImageRgba8U(FRAME_W, FRAME_H)
    rgb.mutable_data[:, :, :3] = VIEW_GREY
    system.GetInputPort("color_image").FixValue(context, rgb)
    system.GetInputPort("depth_image").FixValue(context, ImageDepth32F(FRAME_W, FRAME_H, 1.5))
    system.GetInputPort("robot_state").FixValue(context, robot_x())
    system.GetInputPort("status").FixValue(context, DispatchStatus())
    advance(Simulator(system, context), 0.01)
    return out(system, context, "action")


# -- HF: a tiny InternVL -------------------------------------------------------------------
WORDS = ['{', '}', '[', ']', '"', ':', ',', '.', '<', '>', '/', '-', '_'] + [str(d) for d in range(10)] + [
    "reasoning", "action", "action_information", "summarization", "pick", "place", "nav_to_point",
    "search_scene_frame", "box", "Image", "the", "mug", "robot", "task", "frame", "view"]
CHAT_TEMPLATE = (
    "{% for m in messages %}<|im_start|>{{ m['role'] }}\n{% if m['content'] is string %}{{ m['content'] }}"
    "{% else %}{% for c in m['content'] %}{% if c['type'] == 'image' %}<IMG_CONTEXT>"
    "{% elif c['type'] == 'text' %}{{ c['text'] }}{% endif %}{% endfor %}{% endif %}<|im_end|>\n{% endfor %}"
    "{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}")
TILE = 28  # vision tower input [px]: 2 x 2 patches of 14, pixel-shuffled (0.5) to 1 token


def build_tiny_internvl(path):
    import torch
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import (
        GotOcr2ImageProcessorPil,
        InternVLConfig,
        InternVLForConditionalGeneration,
        InternVLVisionConfig,
        PreTrainedTokenizerFast,
        Qwen2Config,
    )

    from vlm.fetch.hf_agent import internvl_processor_without_video

    specials = ["<unk>", "<pad>", "<|im_start|>", "<|im_end|>", "<img>", "</img>", "<IMG_CONTEXT>", "<video>"]
    vocab = {w: i for i, w in enumerate(specials + WORDS)}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Sequence([pre_tokenizers.WhitespaceSplit(), pre_tokenizers.Punctuation(),
                                                 pre_tokenizers.Digits(individual_digits=True)])
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok, unk_token="<unk>", pad_token="<pad>", eos_token="<|im_end|>",
        extra_special_tokens={"start_image_token": "<img>", "end_image_token": "</img>",
                              "context_image_token": "<IMG_CONTEXT>", "video_token": "<video>"})
    vision = InternVLVisionConfig(hidden_size=16, intermediate_size=32, num_hidden_layers=1, num_attention_heads=2,
                                  image_size=TILE, patch_size=14)
    text = Qwen2Config(vocab_size=len(vocab), hidden_size=32, intermediate_size=64, num_hidden_layers=1,
                       num_attention_heads=2, num_key_value_heads=2, max_position_embeddings=2048,
                       pad_token_id=1, eos_token_id=3)
    config = InternVLConfig(vision_config=vision, text_config=text, image_token_id=vocab["<IMG_CONTEXT>"],
                            image_seq_length=1, downsample_ratio=0.5, tie_word_embeddings=False)
    torch.manual_seed(0)
    model = InternVLForConditionalGeneration(config).eval()
    image_processor = GotOcr2ImageProcessorPil(size={"height": TILE, "width": TILE}, crop_to_patches=False,
                                               max_patches=1)
    processor = internvl_processor_without_video()(image_processor=image_processor, tokenizer=fast,
                                                   image_seq_length=1, chat_template=CHAT_TEMPLATE)
    model.save_pretrained(path)
    processor.save_pretrained(path)
    # As a released checkpoint names it (the image-only class is the loader's business).
    cfg_path = path / "processor_config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg["processor_class"] = "InternVLProcessor"
    cfg_path.write_text(json.dumps(cfg))
    return path


@pytest.fixture(scope="module")
def tiny_internvl(tmp_path_factory):
    return build_tiny_internvl(tmp_path_factory.mktemp("tiny_internvl"))


@pytest.fixture(scope="module")
def hf_agent(tiny_internvl):
    from vlm.fetch.hf_agent import HfAgent

    return HfAgent(model_dir=tiny_internvl, template=None, trust_remote_code=False, max_new_tokens=8,
                   threads=2, image_size=32)


def test_hf_agent_decides_deterministically_with_nine_images_in_one_chat_turn(hf_agent, tiny_internvl):
    assert hf_agent.name == f"hf:{tiny_internvl}"
    seen = []
    generate = hf_agent.model.generate

    def spy(**kwargs):
        seen.append(kwargs)
        return generate(**kwargs)

    hf_agent.model.generate = spy
    try:
        obs = observation()
        reply = hf_agent.decide(obs)
        assert isinstance(reply, str) and reply.strip()
        # Only the new tokens (at most max_new_tokens words from this word-level tokenizer, not
        # the prompt's hundreds), special tokens removed.
        assert len(reply.split()) <= 8 and "<img>" not in reply and "<|im_end|>" not in reply
        assert hf_agent.decide(obs) == reply  # greedy: deterministic
    finally:
        del hf_agent.model.generate
    kwargs = seen[0]
    tok = hf_agent.tokenizer
    ids = kwargs["input_ids"][0].tolist()
    assert kwargs["pixel_values"].shape == (9, 3, TILE, TILE)  # nine images, one tile each
    assert ids.count(tok.convert_tokens_to_ids("<img>")) == 9
    assert ids.count(tok.convert_tokens_to_ids("<IMG_CONTEXT>")) == 9
    gen = kwargs["generation_config"]
    assert gen.do_sample is False and gen.max_new_tokens == 8
    text = hf_agent.prompt_text(hf_agent.prompts.build(obs))
    assert text.startswith("<|im_start|>user\n") and text.endswith("<|im_start|>assistant\n")
    assert text.count("<IMG_CONTEXT>") == 9 and "Image-9:<IMG_CONTEXT>" in text and INSTRUCTION in text


def test_hf_agent_without_a_chat_template_uses_the_image_token(hf_agent):
    processor, tokenizer = hf_agent.processor, hf_agent.tokenizer
    saved = processor.chat_template, tokenizer.chat_template
    processor.chat_template = tokenizer.chat_template = None
    try:
        prompt = hf_agent.prompts.build(observation())
        text = hf_agent.prompt_text(prompt)
    finally:
        processor.chat_template, tokenizer.chat_template = saved
    assert text == prompt.text.replace("<image>", "<IMG_CONTEXT>")


def test_hf_agent_random_reply_becomes_a_parse_error_in_the_owmm_agent(hf_agent, kin):
    action = run_owmm_agent(kin, hf_agent)
    assert action.seq == 1 and not action.reply.startswith("<policy error")
    assert action.reply == hf_agent.decide(observation(step=1, outcomes=(), summaries=()))
    assert isinstance(action.parsed, ParseError)  # a wrong decision, not a crash


def test_hf_agent_template_file_is_used(tiny_internvl, tmp_path):
    from vlm.fetch.hf_agent import HfAgent

    path = tmp_path / "t.txt"
    path.write_text("<image>" * 9 + "Robot task: {instruction}", encoding="utf-8")
    agent = HfAgent(model_dir=tiny_internvl, template=str(path), max_new_tokens=2, threads=2, image_size=32)
    text = agent.prompt_text(agent.prompts.build(observation()))
    assert text == (f"<|im_start|>user\n{'<IMG_CONTEXT>' * 9}Robot task: {INSTRUCTION}<|im_end|>\n"
                    "<|im_start|>assistant\n")


def test_factory_builds_an_hf_agent_from_its_spec(tiny_internvl):
    from vlm.fetch.agents import agent_name, make_policy
    from vlm.fetch.hf_agent import HfAgent

    policy = make_policy(f"hf:{tiny_internvl},max_new_tokens=3,image_size=32,threads=2")
    assert isinstance(policy, HfAgent) and agent_name(policy) == f"hf:{tiny_internvl}"
    assert policy.max_new_tokens == 3 and policy.prompts.image_size == 32
    assert isinstance(policy.decide(observation()), str)


def test_hf_agent_missing_directory_or_config_is_a_one_line_error(tmp_path):
    from vlm.fetch.hf_agent import HfAgent

    with pytest.raises(UserError, match="no such model directory") as e:
        HfAgent(model_dir=tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in str(e.value)
    with pytest.raises(UserError, match="no config.json") as e:
        HfAgent(model_dir=tmp_path)
    assert str(tmp_path) in str(e.value) and "\n" not in str(e.value)
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "internvl", "auto_map": {"AutoModel": "x.Y"}}))
    with pytest.raises(UserError, match="trust_remote_code"):
        HfAgent(model_dir=tmp_path)


def test_hf_agent_checkpoint_without_weights_is_a_one_line_error(tiny_internvl, tmp_path):
    from vlm.fetch.hf_agent import HfAgent

    for name in ("config.json", "processor_config.json", "tokenizer.json", "tokenizer_config.json",
                 "chat_template.jinja"):
        if (tiny_internvl / name).exists():
            (tmp_path / name).write_bytes((tiny_internvl / name).read_bytes())
    with pytest.raises(UserError, match="cannot load the model") as e:
        HfAgent(model_dir=tmp_path)
    assert str(tmp_path) in str(e.value) and "\n" not in str(e.value)


# -- OpenAI-compatible server --------------------------------------------------------------
CANNED = json.dumps({"reasoning": "The mug is on the table in frame 3.", "action": "search_scene_frame",
                     "action_information": 3, "summarization": "Going to frame 3."})


class _QuietServer(ThreadingHTTPServer):
    def handle_error(self, request, client_address):  # a client that gave up (timeout test)
        pass


class FakeServer:
    """An http.server on 127.0.0.1 (port 0, its own thread) that records each request.
    mode: "ok" (canned OWMM reply), "500", "not_json", "no_choices", "slow"."""

    def __init__(self, mode="ok"):
        self.mode, self.requests = mode, []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def _send(self, code, body: bytes, ctype="application/json"):
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self):
                server.requests.append(("GET", self.path, dict(self.headers), None))
                if self.path == "/v1/models":
                    self._send(200, json.dumps({"object": "list", "data": [{"id": "owmm-8b"}, {"id": "x"}]}).encode())
                else:
                    self._send(404, b'{"error": "not found"}')

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                server.requests.append(("POST", self.path, dict(self.headers), body))
                if server.mode == "500":
                    self._send(500, b'{"error": "out of memory"}')
                elif server.mode == "not_json":
                    self._send(200, b"<html>gateway</html>", "text/html")
                elif server.mode == "no_choices":
                    self._send(200, b'{"id": "x", "choices": []}')
                else:
                    if server.mode == "slow":
                        time.sleep(1.0)
                    reply = {"id": "c1", "object": "chat.completion",
                             "choices": [{"index": 0, "message": {"role": "assistant", "content": CANNED},
                                          "finish_reason": "stop"}]}
                    self._send(200, json.dumps(reply).encode())

        self.httpd = _QuietServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                       daemon=True)
        self.thread.start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server(request):
    s = FakeServer(getattr(request, "param", "ok"))
    yield s
    s.close()


def closed_port_url() -> str:
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    return f"http://127.0.0.1:{port}/v1"


def test_openai_agent_posts_one_user_turn_with_nine_images_in_order(server, monkeypatch):
    from vlm.fetch.openai_agent import OpenAiAgent

    monkeypatch.setenv("OWMM_TEST_KEY", "sk-test-123")
    agent = OpenAiAgent(url=server.url + "/", model="owmm-38b", template=None, timeout=10.0, max_tokens=300,
                        api_key_env="OWMM_TEST_KEY", image_size=24)
    assert agent.name == f"openai:{server.url},model=owmm-38b"
    obs = observation()
    reply = agent.decide(obs)
    assert reply == CANNED and parse_reply(reply) == ParsedAction(
        action="search_scene_frame", frame=3, reasoning="The mug is on the table in frame 3.",
        summarization="Going to frame 3.")
    ((method, path, headers, body),) = server.requests
    assert (method, path) == ("POST", "/v1/chat/completions")
    assert headers["Authorization"] == "Bearer sk-test-123"
    assert body["temperature"] == 0 and body["max_tokens"] == 300 and body["model"] == "owmm-38b"
    (message,) = body["messages"]
    assert message["role"] == "user"
    parts = message["content"]
    images = [p for p in parts if p["type"] == "image_url"]
    assert len(images) == 9 and all(p["image_url"]["url"].startswith("data:image/png;base64,") for p in images)
    # The text pieces and the images in prompt order: joining them back gives the prompt.
    joined = "".join(p["text"] if p["type"] == "text" else "<image>" for p in parts)
    assert joined == build_prompt(obs.instruction, obs.history_text())
    import base64
    import io

    from PIL import Image
    decoded = [Image.open(io.BytesIO(base64.b64decode(p["image_url"]["url"].split(",", 1)[1]))) for p in images]
    assert all(im.size == (24, 24) for im in decoded)
    assert [int(np.asarray(im.convert("RGB"))[12, 12, 0]) for im in decoded] == FRAME_GREYS + [VIEW_GREY]


def test_openai_agent_sends_no_authorization_without_the_key(server, monkeypatch):
    from vlm.fetch.openai_agent import OpenAiAgent

    monkeypatch.delenv("OWMM_UNSET_KEY", raising=False)
    OpenAiAgent(url=server.url, model="m", api_key_env="OWMM_UNSET_KEY", image_size=16).decide(observation())
    assert "Authorization" not in server.requests[0][2]


def test_openai_agent_asks_the_server_for_its_model_once(server):
    from vlm.fetch.openai_agent import OpenAiAgent

    agent = OpenAiAgent(url=server.url, image_size=16)
    assert agent.model == "owmm-8b" and agent.name == f"openai:{server.url},model=owmm-8b"
    agent.decide(observation())
    agent.decide(observation())
    assert [(m, p) for m, p, _, _ in server.requests] == [
        ("GET", "/v1/models"), ("POST", "/v1/chat/completions"), ("POST", "/v1/chat/completions")]
    assert server.requests[1][3]["model"] == "owmm-8b"


def no_wait(seconds):  # the retry loop's sleep in these tests
    pass


def test_openai_agent_model_discovery_failure_is_a_one_line_error():
    from vlm.fetch.openai_agent import OpenAiAgent

    url = closed_port_url()
    with pytest.raises(UserError, match="cannot ask the server for its models") as e:
        OpenAiAgent(url=url, timeout=2.0, sleep=no_wait)
    assert f"{url}/models" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("server, reason", [
    ("not_json", "not JSON"), ("no_choices", "no choices[0].message.content"),
], indirect=["server"])
def test_openai_agent_unusable_answer_is_a_one_line_error_naming_the_url(server, reason, caplog, kin):
    from vlm.fetch.openai_agent import OpenAiAgent, OpenAiError

    agent = OpenAiAgent(url=server.url, model="m", timeout=5.0, image_size=16, sleep=no_wait)
    with caplog.at_level("WARNING"), pytest.raises(OpenAiError) as e:
        agent.decide(observation())
    message = str(e.value)
    assert message.startswith(f"{server.url}/chat/completions: ") and reason in message and "\n" not in message
    assert reason in caplog.text
    assert len(server.requests) == 1  # a healthy server's answer is not asked for again
    action = run_owmm_agent(kin, agent)  # through the agent system: an invalid reply, not a crash
    assert action.reply.startswith("<policy error: OpenAiError: ") and server.url in action.reply
    assert isinstance(action.parsed, ParseError) and not action.unavailable


@pytest.mark.parametrize("server", ["500"], indirect=True)
def test_openai_agent_server_error_after_the_retries_is_no_reply(server, caplog, kin):
    from common.http_retry import RetryPolicy, ServerUnavailable
    from vlm.fetch.openai_agent import OpenAiAgent

    agent = OpenAiAgent(url=server.url, model="m", timeout=5.0, image_size=16, sleep=no_wait,
                        retry=RetryPolicy(attempts=3, backoff=0.1, max_backoff=0.1, deadline=60.0))
    with caplog.at_level("WARNING"), pytest.raises(ServerUnavailable) as e:
        agent.decide(observation())
    message = str(e.value)
    assert message.startswith(f"{server.url}/chat/completions: ") and "HTTP 500" in message and "3 tries" in message
    assert "\n" not in message and "HTTP 500" in caplog.text and len(server.requests) == 3
    action = run_owmm_agent(kin, agent)  # through the agent system: no reply, not an invalid one
    assert action.reply == "" and action.parsed is None and "HTTP 500" in action.unavailable


def test_openai_agent_closed_port_and_timeout_are_one_line_errors(kin):
    from common.http_retry import RetryPolicy, ServerUnavailable
    from vlm.fetch.openai_agent import OpenAiAgent

    url = closed_port_url()
    agent = OpenAiAgent(url=url, model="m", timeout=2.0, image_size=16, sleep=no_wait)
    with pytest.raises(ServerUnavailable) as e:
        agent.decide(observation())
    assert str(e.value).startswith(f"{url}/chat/completions: ") and "refused" in str(e.value).lower()
    action = run_owmm_agent(kin, agent)
    assert url in action.unavailable and action.parsed is None
    slow = FakeServer("slow")
    try:
        with pytest.raises(ServerUnavailable, match="timed out after 0.2 s"):
            OpenAiAgent(url=slow.url, model="m", timeout=0.2, image_size=16, sleep=no_wait,
                        retry=RetryPolicy(attempts=2)).decide(observation())
    finally:
        slow.close()


def test_factory_builds_a_working_openai_agent(server):
    from vlm.fetch.agents import agent_name, make_policy
    from vlm.fetch.openai_agent import OpenAiAgent

    policy = make_policy(f"openai:{server.url},model=m,image_size=32,max_tokens=64")
    assert isinstance(policy, OpenAiAgent) and agent_name(policy) == f"openai:{server.url},model=m"
    assert policy.decide(observation()) == CANNED
    body = server.requests[0][3]
    assert body["model"] == "m" and body["max_tokens"] == 64
