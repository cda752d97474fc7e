"""The GR00T N1.5 prompt against the official Eagle 2.5 rendering (chat template + processor expansion)."""

from __future__ import annotations

import re

import jinja2

from backbones.gr00t_n15.prompt import PromptBuilder
from backbones.gr00t_n15.tokenizer import IMAGE_CONTEXT, build_offline_tokenizer

# The "chat_template" of NVIDIA/Isaac-GR00T gr00t/model/backbone/eagle2_hg_model/chat_template.json (the
# N1.5 Eagle 2.5 assets, commit 338d3ec; lerobot's eagle2hg-processor-groot-n1p5 ships the same assets).
OFFICIAL_CHAT_TEMPLATE = (
    "{% set image_count = namespace(value=0) %}{% set video_count = namespace(value=0) %}"
    "{% for message in messages %}{% if loop.first and message['role'] != 'system' %}"
    "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n{% endif %}"
    "<|im_start|>{{ message['role'] }}\n{% if message['content'] is string %}"
    "{{ message['content'] }}<|im_end|>\n{% else %}{% for content in message['content'] %}"
    "{% if content['type'] == 'image' or 'image' in content or 'image_url' in content %}"
    "{% set image_count.value = image_count.value + 1 %}{% if add_vision_id %}"
    "<image {{ image_count.value }}>{% endif %}<image-{{ image_count.value }}>"
    "{% elif content['type'] == 'video' or 'video' in content %}"
    "{% set video_count.value = video_count.value + 1 %}{% if add_vision_id %}"
    "<video {{ video_count.value }}>{% endif %}<video-{{ video_count.value }}>"
    "{% elif 'text' in content %}{{ content['text'] }}{% endif %}{% endfor %}<|im_end|>\n{% endif %}"
    "{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)

# What the official pipeline feeds the tokenizer for one 1-tile image and the instruction "pick up the cup"
# with 3 tokens per tile: lerobot 0.4.4 GrootEagleEncodeStep builds [{"role": "user", "content": [image,
# {"type": "text", "text": str([lang])}]}] and calls apply_chat_template(add_generation_prompt=True), then
# Eagle2_5_VLProcessor.replace_media_placeholder turns "<image-1>" into
# f"<image 1><img>{'<IMG_CONTEXT>' * tiles * tokens_per_tile}</img>" (processing_eagle2_5_vl.py).
OFFICIAL_ONE_IMAGE = (
    "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n"
    "<|im_start|>user\n<image 1><img><IMG_CONTEXT><IMG_CONTEXT><IMG_CONTEXT></img>"
    "['pick up the cup']<|im_end|>\n<|im_start|>assistant\n"
)


def _official_render(instruction: str, num_images: int, tokens_per_image: int) -> str:
    """The official chat template rendered by jinja2, then the processor's placeholder expansion."""
    content = [{"type": "image", "image": None}] * num_images + [{"type": "text", "text": str([instruction])}]
    text = jinja2.Template(OFFICIAL_CHAT_TEMPLATE).render(
        messages=[{"role": "user", "content": content}], add_generation_prompt=True
    )
    block = lambda m: f"<image {m.group(1)}><img>{IMAGE_CONTEXT * tokens_per_image}</img>"  # noqa: E731
    return re.sub(r"<image-(\d+)>", block, text)


def test_the_official_template_renders_the_recorded_string():
    assert _official_render("pick up the cup", 1, 3) == OFFICIAL_ONE_IMAGE


def test_prompt_matches_the_official_rendering_token_for_token():
    tokenizer = build_offline_tokenizer()
    prompt = PromptBuilder(tokenizer)(["pick up the cup"], num_views=1, tokens_per_image=3)
    ids = prompt.input_ids[0].tolist()
    assert tokenizer.decode(ids) == OFFICIAL_ONE_IMAGE
    assert ids == tokenizer(OFFICIAL_ONE_IMAGE, add_special_tokens=False)["input_ids"]
    assert prompt.image_positions.sum().item() == 3


def test_two_views_and_left_padding_match_the_official_rendering():
    tokenizer = build_offline_tokenizer()
    prompt = PromptBuilder(tokenizer)(["go", "a longer one"], num_views=2, tokens_per_image=2)
    for row, text in enumerate(["go", "a longer one"]):
        real = prompt.input_ids[row][prompt.attention_mask[row]].tolist()
        official = _official_render(text, 2, 2)
        assert real == tokenizer(official, add_special_tokens=False)["input_ids"]
    assert prompt.view_index[1][prompt.image_positions[1]].tolist() == [0, 0, 1, 1]
