"""A local transformers vision-language checkpoint as the Fetch agent (OWMM-Agent's model
class: InternVL; `--agent hf:DIR[,template=FILE][,max_new_tokens=N][,threads=N]`).

Loading: the directory must be a LOCAL transformers checkpoint (config.json, safetensors
weights, processor / tokenizer files). The hub is switched off before transformers is
imported and everything is loaded with `local_files_only=True`: nothing is downloaded. The
model is `AutoModelForImageTextToText` (InternVL: `InternVLForConditionalGeneration`, the
transformers-native "-hf" format; LLaVA, Qwen2-VL, ... load the same way) in float32 on the
CPU, the processor `AutoProcessor`. transformers builds an InternVL processor only with its
video processor, which needs torchvision; this project does not install torchvision, so for
`model_type: internvl` without it the processor is built from the same files without the
video part (images are all the agent sends). A directory whose model ships its own code
(`auto_map` in config.json, e.g. OpenGVLab's original InternVL2.5 / OWMM-Agent releases) is
refused unless `trust_remote_code=1`. A missing directory, no config.json or a checkpoint
that does not load is a one-line UserError naming the directory.

One decision: the prompt of vlm/fetch/prompt.py (nine images, 512 x 512 by default, and the
OWMM-Agent text or the template file's) becomes one user turn whose content interleaves the
images and the text pieces, rendered by the processor's chat template; without a chat
template, a plain prompt with the processor's image token in place of each `<image>`. Greedy
decoding (`do_sample=False`, at most `max_new_tokens`), so the same observation always gives
the same reply. `decide` returns only the newly generated text (special tokens removed,
stripped); the agent system parses it with owmm_schema.parse_reply.
"""
from __future__ import annotations

import copy
import functools
import json
import logging
import threading
from pathlib import Path

from common.errors import UserError
from vlm.fetch.observation import Observation
from vlm.fetch.prompt import DEFAULT_IMAGE_SIZE, Prompt, PromptBuilder
from vlm.hf_backend import _offline, needs_remote_code

log = logging.getLogger(__name__)


def _one_line(e: BaseException, n: int = 300) -> str:
    return " ".join(str(e).split())[:n] or type(e).__name__


@functools.lru_cache(maxsize=1)
def internvl_processor_without_video():
    """InternVLProcessor without its video processor (which needs torchvision): the same
    token expansion and image patches for image-only prompts."""
    from transformers import InternVLProcessor

    class InternVLImageProcessorOnly(InternVLProcessor):
        def __init__(self, image_processor=None, tokenizer=None, image_seq_length: int = 256,
                     chat_template=None, **kwargs):
            super().__init__(image_processor=image_processor, tokenizer=tokenizer, video_processor=None,
                             image_seq_length=image_seq_length, chat_template=chat_template, **kwargs)

    return InternVLImageProcessorOnly


def _read_config(model_dir: Path) -> dict:
    try:
        cfg = json.loads((model_dir / "config.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise UserError(f"{model_dir}: cannot read config.json ({_one_line(e, 200)})") from None
    if not isinstance(cfg, dict):
        raise UserError(f"{model_dir}: config.json is not a JSON object")
    return cfg


def load_processor(model_dir: Path, *, model_type: str, trust_remote_code: bool):
    from transformers import AutoProcessor
    from transformers.utils import is_torchvision_available

    if model_type == "internvl" and not is_torchvision_available():
        return internvl_processor_without_video().from_pretrained(str(model_dir), local_files_only=True)
    return AutoProcessor.from_pretrained(str(model_dir), local_files_only=True, trust_remote_code=trust_remote_code)


class HfAgent:
    """A local image-text-to-text checkpoint answering OWMM-Agent prompts (a Policy)."""

    def __init__(self, *, model_dir: str | Path, template: str | Path | None = None,
                 trust_remote_code: bool = False, max_new_tokens: int = 512, threads: int = 2,
                 image_size: int = DEFAULT_IMAGE_SIZE):
        _offline()
        model_dir = Path(model_dir)
        if not model_dir.is_dir():
            raise UserError(f"{model_dir}: no such model directory")
        if not (model_dir / "config.json").is_file():
            raise UserError(f"{model_dir}: not a transformers model directory (no config.json)")
        cfg = _read_config(model_dir)
        if needs_remote_code(model_dir) and not trust_remote_code:
            raise UserError(f"{model_dir}: this model ships its own code (auto_map in config.json); "
                            "pass trust_remote_code=1 (--trust-remote-code) to run it")
        self.prompts = PromptBuilder(template=template, image_size=image_size)  # template errors first
        self.max_new_tokens = int(max_new_tokens)
        self.threads = max(1, int(threads))
        import torch
        from transformers import AutoModelForImageTextToText
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
        self._torch = torch
        # torch's thread count is process-wide and costly to change: set once, here.
        if torch.get_num_threads() != self.threads:
            torch.set_num_threads(self.threads)
        try:
            self.processor = load_processor(model_dir, model_type=str(cfg.get("model_type", "")),
                                            trust_remote_code=trust_remote_code)
            self.model = AutoModelForImageTextToText.from_pretrained(
                str(model_dir), local_files_only=True, trust_remote_code=trust_remote_code, dtype=torch.float32)
        except (OSError, ValueError, KeyError, TypeError, AttributeError, ImportError) as e:
            raise UserError(f"{model_dir}: cannot load the model ({_one_line(e)})") from None
        self.model.eval()
        self.tokenizer = getattr(self.processor, "tokenizer", None)
        if self.tokenizer is None:
            raise UserError(f"{model_dir}: the processor has no tokenizer")
        self.name = f"hf:{model_dir}"
        self.model_dir = model_dir
        self.generation_config = self._greedy_config()
        self._lock = threading.Lock()

    def _greedy_config(self):
        gen = copy.deepcopy(self.model.generation_config)
        gen.do_sample = False
        gen.num_beams = 1
        gen.temperature = gen.top_p = gen.top_k = None
        gen.max_new_tokens = self.max_new_tokens
        gen.max_length = None
        if gen.pad_token_id is None:
            pad = self.tokenizer.pad_token_id
            gen.pad_token_id = pad if pad is not None else self.tokenizer.eos_token_id
        return gen

    # -- the prompt ------------------------------------------------------------------------
    def _image_tokens(self) -> list[str]:
        """Special image tokens of the processor: never let them appear in a text piece (they
        would add or break image slots)."""
        out = []
        for owner in (self.processor, self.tokenizer):
            for attr in ("image_token", "start_image_token", "end_image_token", "video_token",
                         "context_image_token", "boi_token", "eoi_token"):
                t = getattr(owner, attr, None)
                if isinstance(t, str) and t and t not in out:
                    out.append(t)
        return out

    def _clean(self, text: str) -> str:
        for t in self._image_tokens():
            text = text.replace(t, "")
        return text

    def prompt_text(self, prompt: Prompt) -> str:
        """The model's input text for `prompt`: the chat template's rendering of one user turn
        (images and text pieces interleaved), or a plain prompt with the image token."""
        segments = [(kind, self._clean(value) if kind == "text" else value) for kind, value in prompt.segments()]
        template = getattr(self.processor, "chat_template", None) or getattr(self.tokenizer, "chat_template", None)
        if template:
            content = [{"type": "image"} if kind == "image" else {"type": "text", "text": value}
                       for kind, value in segments]
            return self.processor.apply_chat_template([{"role": "user", "content": content}],
                                                      add_generation_prompt=True, tokenize=False)
        image_token = getattr(self.processor, "image_token", None) or "<image>"
        return "".join(image_token if kind == "image" else value for kind, value in segments)

    def inputs(self, observation: Observation):
        """The processor's tensors for one decision (input_ids, attention_mask, pixel_values)."""
        prompt = self.prompts.build(observation)
        return self.processor(text=[self.prompt_text(prompt)], images=list(prompt.images), return_tensors="pt")

    # -- one decision ----------------------------------------------------------------------
    def decide(self, observation: Observation) -> str:
        torch = self._torch
        inputs = self.inputs(observation)
        with self._lock, torch.inference_mode():
            out = self.model.generate(**inputs, generation_config=self.generation_config)
        new = out[0, inputs["input_ids"].shape[1]:]
        return self.tokenizer.decode(new, skip_special_tokens=True).strip()
