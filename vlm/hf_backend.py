"""A transformers vision-language model as a yes/no backend.

Loads a LOCAL model directory with `AutoProcessor` + `AutoModelForImageTextToText`
(`local_files_only=True`, the hub switched off before transformers is imported: nothing is
ever downloaded). Built-in architectures (Qwen2-VL / Qwen2.5-VL, SmolVLM / Idefics3,
InternVL, LLaVA, ...) need nothing else; a directory that ships its own modelling code
(Molmo-7B-O: `auto_map` in config.json) is refused unless `trust_remote_code=True`
(`--trust-remote-code`).

Each question becomes one user turn, the image plus "QUESTION Answer yes or no.", through
the processor's chat template (or a plain "<image>\\nQUESTION Answer yes or no.\\nAnswer:"
prompt when it has none). One forward pass gives the next-token logits; with l_yes and
l_no the largest logits over the token ids that spell "Yes"/"yes"/" Yes"/... and
"No"/"no"/..., p_yes = exp(l_yes) / (exp(l_yes) + exp(l_no)). Deterministic (no sampling)
and a probability for the tree's confidence. Questions are asked one at a time along the
tree's path (`batched = False`).
"""
from __future__ import annotations

import json
import logging
import os
import threading
from pathlib import Path
from typing import Sequence

import numpy as np

from common.errors import UserError
from vlm.backend import BackendBase, as_rgb

log = logging.getLogger(__name__)

SUFFIX = " Answer yes or no."
YES_WORDS = ("Yes", "yes", " Yes", " yes", "YES")
NO_WORDS = ("No", "no", " No", " no", "NO")


def _offline() -> None:
    os.environ["HF_HUB_OFFLINE"] = "1"
    os.environ["TRANSFORMERS_OFFLINE"] = "1"
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")


def needs_remote_code(model_dir: Path) -> bool:
    try:
        cfg = json.loads((model_dir / "config.json").read_text())
    except (OSError, ValueError):
        return False
    return bool(cfg.get("auto_map")) or "molmo" in str(cfg.get("model_type", "")).lower()


class HfBackend(BackendBase):
    batched = False

    def __init__(self, *, model_dir: Path | str, trust_remote_code: bool = False, threads: int = 2):
        _offline()
        model_dir = Path(model_dir)
        if not (model_dir / "config.json").is_file():
            raise UserError(f"{model_dir}: not a transformers model directory (no config.json)")
        if needs_remote_code(model_dir) and not trust_remote_code:
            raise UserError(f"{model_dir}: this model ships its own code (auto_map / Molmo); "
                            "pass --trust-remote-code to run it")
        import torch
        from transformers import AutoModelForImageTextToText, AutoProcessor
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
        self._torch = torch
        self.threads = max(1, int(threads))
        try:
            self.processor = AutoProcessor.from_pretrained(
                str(model_dir), local_files_only=True, trust_remote_code=trust_remote_code)
            self.model = AutoModelForImageTextToText.from_pretrained(
                str(model_dir), local_files_only=True, trust_remote_code=trust_remote_code, dtype=torch.float32)
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise UserError(f"{model_dir}: cannot load the model ({' '.join(str(e).split())[:300]})") from None
        self.model.eval()
        self.name = f"hf:{model_dir}"
        tok = getattr(self.processor, "tokenizer", None)
        if tok is None:
            raise UserError(f"{model_dir}: the processor has no tokenizer")
        self.tokenizer = tok
        self.yes_ids = self._word_ids(YES_WORDS)
        self.no_ids = self._word_ids(NO_WORDS)
        if not self.yes_ids or not self.no_ids:
            raise UserError(f"{model_dir}: the tokenizer has no single token for 'Yes' / 'No'")
        self._lock = threading.Lock()
        # torch's thread count is process-wide and costly to change: set once, here.
        if torch.get_num_threads() != self.threads:
            torch.set_num_threads(self.threads)

    def _word_ids(self, words) -> list[int]:
        ids = set()
        unk = getattr(self.tokenizer, "unk_token_id", None)
        for w in words:
            enc = self.tokenizer.encode(w, add_special_tokens=False)
            if len(enc) >= 1 and enc[0] != unk:
                ids.add(int(enc[0]))
        return sorted(ids)

    def prompt(self, question: str) -> str:
        text = f"{question.strip()}{SUFFIX}"
        template = getattr(self.processor, "chat_template", None) or getattr(self.tokenizer, "chat_template", None)
        if template:
            messages = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": text}]}]
            return self.processor.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)
        image_token = getattr(self.processor, "image_token", "<image>")
        return f"{image_token}\n{text}\nAnswer:"

    def p_yes(self, image: np.ndarray, question: str) -> float:
        from PIL import Image

        torch = self._torch
        pil = Image.fromarray(as_rgb(image))
        inputs = self.processor(text=[self.prompt(question)], images=[pil], return_tensors="pt")
        with self._lock, torch.inference_mode():
            logits = self.model(**inputs).logits[0, -1].float()
        l_yes = logits[self.yes_ids].max()
        l_no = logits[self.no_ids].max()
        return float(torch.sigmoid(l_yes - l_no))

    def ask(self, image: np.ndarray, question: str) -> tuple[bool, float]:
        p = self.p_yes(image, question)
        return p >= 0.5, p

    def ask_many(self, image: np.ndarray, questions: Sequence[str]) -> list[tuple[bool, float]]:
        return [self.ask(image, q) for q in questions]
