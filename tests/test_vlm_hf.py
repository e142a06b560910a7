"""The transformers backend, offline: a tiny randomly initialised LLaVA (CLIP vision tower
+ Llama text model, built from configs) with a word-level tokenizer made by `tokenizers`,
saved to a temporary directory and loaded back with local_files_only=True."""
import json
import math

import numpy as np
import pytest

from common.errors import UserError

WORDS = ["Yes", "No", "yes", "no", "Is", "there", "a", "the", "it", "Answer", "or", "?", ".", "Answer:",
         "table", "on", "tomato", "fork", "hand", "right", "left", "to", "of", "with", "and", "an", "is"]


def build_tiny_llava(path):
    import torch
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import (
        CLIPImageProcessor,
        CLIPVisionConfig,
        LlamaConfig,
        LlavaConfig,
        LlavaForConditionalGeneration,
        LlavaProcessor,
        PreTrainedTokenizerFast,
    )

    specials = ["<unk>", "<pad>", "<s>", "</s>", "<image>"]
    vocab = {w: i for i, w in enumerate(specials + WORDS)}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="<unk>", pad_token="<pad>",
                                   bos_token="<s>", eos_token="</s>", extra_special_tokens={"image_token": "<image>"})
    image_size, patch = 28, 14
    vision = CLIPVisionConfig(hidden_size=16, intermediate_size=32, num_hidden_layers=1, num_attention_heads=2,
                              image_size=image_size, patch_size=patch, projection_dim=16)
    text = LlamaConfig(vocab_size=len(vocab), hidden_size=32, intermediate_size=64, num_hidden_layers=1,
                       num_attention_heads=2, num_key_value_heads=2, max_position_embeddings=128,
                       pad_token_id=1, bos_token_id=2, eos_token_id=3)
    config = LlavaConfig(vision_config=vision, text_config=text, image_token_index=vocab["<image>"],
                         vision_feature_layer=-1, vision_feature_select_strategy="default")
    torch.manual_seed(0)
    model = LlavaForConditionalGeneration(config).eval()
    image_processor = CLIPImageProcessor(size={"shortest_edge": image_size},
                                         crop_size={"height": image_size, "width": image_size})
    processor = LlavaProcessor(image_processor=image_processor, tokenizer=fast, patch_size=patch,
                               vision_feature_select_strategy="default", image_token="<image>",
                               num_additional_image_tokens=1)
    model.save_pretrained(path, safe_serialization=True)
    processor.save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    return build_tiny_llava(tmp_path_factory.mktemp("tiny_llava"))


def test_hf_backend_reads_a_yes_probability_from_next_token_logits(tiny_dir):
    from vlm.hf_backend import HfBackend

    backend = HfBackend(model_dir=tiny_dir)
    image = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    yes, p = backend.ask(image, "Is there a tomato on the table?")
    assert 0.0 < p < 1.0 and yes == (p >= 0.5)
    # Deterministic: the same question gives the same probability.
    assert backend.ask(image, "Is there a tomato on the table?")[1] == p
    # The probability is the softmax of the "Yes" and "No" logits of the next token.
    import torch
    from PIL import Image
    inputs = backend.processor(text=[backend.prompt("Is there a tomato on the table?")],
                               images=[Image.fromarray(image)], return_tensors="pt")
    with torch.inference_mode():
        logits = backend.model(**inputs).logits[0, -1]
    y, n = logits[backend.yes_ids].max(), logits[backend.no_ids].max()
    assert math.isclose(p, float(torch.softmax(torch.stack([y, n]), 0)[0]), rel_tol=1e-5)


def test_hf_backend_walks_the_tree_to_a_leaf(tiny_dir):
    from vlm.classify import make_classifier

    clf = make_classifier(f"hf:{tiny_dir}")
    out = clf.classify(np.full((300, 500, 3), 120, np.uint8))  # other size and aspect
    assert len(out.trace) >= 1
    assert out.key in clf.tree.labels or out.key == clf.tree.unknown
    assert all(a in ("yes", "no") and 0.0 <= p <= 1.0 for _, a, p in out.trace)


def test_model_with_its_own_code_needs_trust_remote_code(tmp_path):
    from vlm.hf_backend import HfBackend

    (tmp_path / "config.json").write_text(json.dumps({"model_type": "molmo", "auto_map": {"AutoConfig": "x.Y"}}))
    with pytest.raises(UserError, match="--trust-remote-code"):
        HfBackend(model_dir=tmp_path)


def test_directory_without_a_model_is_one_line_error(tmp_path):
    from vlm.classify import make_classifier

    with pytest.raises(UserError, match="config.json"):
        make_classifier(f"hf:{tmp_path}")
