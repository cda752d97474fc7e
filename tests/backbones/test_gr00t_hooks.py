"""The hook seam: video/query tokens reach the actions, padding never does, one VLM pass per chunk."""

from __future__ import annotations

import pytest
import torch

from framework.core.hooks import HookInputs

D = 64  # tiny VLM width


def _actions(model, batch, hooks=None, image_mask=None, images=None, instructions=None, state=None):
    with torch.no_grad():
        vl = model.encode(
            batch.images if images is None else images,
            batch.instructions if instructions is None else instructions,
            hooks=hooks,
            image_mask=image_mask,
        )
        n = vl.phi.shape[0]
        return model.sample_actions(
            vl,
            batch.state if state is None else state,
            batch.embodiment_id[:n],
            action_dim=7,
            noise=batch.noise[:n],
        )


def _tokens(batch: int, n: int, seed: int) -> torch.Tensor:
    return torch.randn(batch, n, D, generator=torch.Generator().manual_seed(seed))


def test_video_tokens_change_the_actions(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    base = _actions(model, batch)
    with_video = _actions(model, batch, HookInputs(video_tokens=_tokens(2, 3, 1)))
    other_video = _actions(model, batch, HookInputs(video_tokens=_tokens(2, 3, 2)))
    assert (with_video - base).abs().max() > 1e-3
    assert (with_video - other_video).abs().max() > 1e-3


def test_query_tokens_change_the_actions(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    video = _tokens(2, 3, 1)
    base = _actions(model, batch, HookInputs(video_tokens=video))
    with_query = _actions(model, batch, HookInputs(video_tokens=video, query_tokens=_tokens(2, 4, 5)))
    assert (with_query - base).abs().max() > 1e-3


def test_hook_outputs_split_by_origin(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    video_mask = torch.tensor([[True, True, False], [True, False, False]])
    hooks = HookInputs(video_tokens=_tokens(2, 3, 1), video_mask=video_mask, query_tokens=_tokens(2, 4, 2))
    with torch.no_grad():
        vl = model.encode(batch.images, batch.instructions, hooks=hooks)
    assert vl.psi.shape == (2, 3, D) and vl.z.shape == (2, 4, D)
    assert torch.equal(vl.psi_mask, video_mask)
    assert vl.z_mask.all()
    assert vl.tokens.shape == (2, vl.phi.shape[1] + 7, D)
    assert torch.equal(vl.mask, torch.cat([vl.phi_mask, vl.psi_mask, vl.z_mask], 1))
    # Masked positions are exactly zero and every state is finite.
    assert torch.isfinite(vl.tokens).all()
    assert (vl.tokens[~vl.mask] == 0).all()
    assert (vl.tokens[vl.mask].abs().sum(-1) > 0).all()


def test_masked_video_tokens_do_not_change_the_actions(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    video = _tokens(2, 3, 1)
    base = _actions(model, batch, HookInputs(video_tokens=video))
    # Two extra video tokens, masked out, with large random content.
    padded = torch.cat([video, 10 * _tokens(2, 2, 9)], dim=1)
    mask = torch.tensor([[True] * 3 + [False] * 2] * 2)
    out = _actions(model, batch, HookInputs(video_tokens=padded, video_mask=mask))
    torch.testing.assert_close(out, base, atol=1e-5, rtol=0)
    # Masked tokens *between* real ones: content of the masked slot does not matter either.
    interleaved_mask = torch.tensor([[True, False, True, True], [True, False, True, True]])
    a = torch.cat([video[:, :1], _tokens(2, 1, 3), video[:, 1:]], dim=1)
    b = torch.cat([video[:, :1], 5 * _tokens(2, 1, 4), video[:, 1:]], dim=1)
    out_a = _actions(model, batch, HookInputs(video_tokens=a, video_mask=interleaved_mask))
    out_b = _actions(model, batch, HookInputs(video_tokens=b, video_mask=interleaved_mask))
    torch.testing.assert_close(out_a, out_b, atol=1e-5, rtol=0)
    torch.testing.assert_close(out_a, base, atol=1e-5, rtol=0)  # positions do not shift either


def test_masked_query_tokens_do_not_change_the_actions(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    query = _tokens(2, 2, 1)
    base = _actions(model, batch, HookInputs(query_tokens=query))
    padded = torch.cat([query, 10 * _tokens(2, 3, 7)], dim=1)
    mask = torch.tensor([[True, True, False, False, False]] * 2)
    out = _actions(model, batch, HookInputs(query_tokens=padded, query_mask=mask))
    torch.testing.assert_close(out, base, atol=1e-5, rtol=0)


def test_left_padded_language_does_not_change_the_actions(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    hooks = HookInputs(video_tokens=_tokens(2, 3, 1), query_tokens=_tokens(2, 2, 2))
    long_text = "a much longer instruction that forces left padding of the first row"
    together = _actions(model, batch, hooks, instructions=[batch.instructions[0], long_text])
    with torch.no_grad():
        vl = model.encode(batch.images, [batch.instructions[0], long_text], hooks=hooks)
    assert (~vl.phi_mask[0]).sum() > 20 and vl.phi_mask[1].all()  # row 0 really is left-padded
    alone_hooks = HookInputs(video_tokens=hooks.video_tokens[:1], query_tokens=hooks.query_tokens[:1])
    alone = _actions(
        model,
        batch,
        alone_hooks,
        images=batch.images[:1],
        instructions=[batch.instructions[0]],
        state=batch.state[:1],
    )
    torch.testing.assert_close(together[:1], alone, atol=1e-5, rtol=0)


def test_masked_image_views_do_not_change_the_actions(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    image_mask = torch.tensor([[True, False], [True, True]])
    changed = batch.images.clone()
    changed[0, 1] = 255 - changed[0, 1]
    a = _actions(model, batch, image_mask=image_mask)
    b = _actions(model, batch, image_mask=image_mask, images=changed)
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)
    # The same pixel change in a view that is not masked does change the actions.
    c = _actions(model, batch, images=changed)
    assert (c[0] - _actions(model, batch)[0]).abs().max() > 1e-3
    # Masking a view changes what the model sees.
    assert (a[0] - _actions(model, batch)[0]).abs().max() > 1e-3


def test_unmasked_padding_leaks_when_mask_vl_padding_is_false(build_tiny, make_batch):
    # The official N1.5 quirk (no encoder mask in the DiT / VL self-attention): padded tokens are seen.
    model, batch = build_tiny(mask_vl_padding=False), make_batch()
    video = _tokens(2, 3, 1)
    base = _actions(model, batch, HookInputs(video_tokens=video))
    padded = torch.cat([video, 10 * _tokens(2, 2, 9)], dim=1)
    mask = torch.tensor([[True] * 3 + [False] * 2] * 2)
    out = _actions(model, batch, HookInputs(video_tokens=padded, video_mask=mask))
    assert (out - base).abs().max() > 1e-4


def test_gradients_reach_hook_tokens_through_the_frozen_llm(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    model.train()
    assert not any(p.requires_grad for p in model.backbone.eagle_model.language_model.parameters())
    video = _tokens(2, 3, 1).requires_grad_(True)
    query = _tokens(2, 2, 2).requires_grad_(True)
    mask = torch.tensor([[True, True, False], [True, True, True]])
    vl = model.encode(batch.images, batch.instructions, HookInputs(video, mask, query))
    loss = model.action_loss(vl, batch.state, batch.actions, batch.action_is_pad, batch.embodiment_id)
    loss.backward()
    assert torch.isfinite(video.grad).all() and torch.isfinite(query.grad).all()
    assert video.grad[0, :2].abs().sum() > 0 and query.grad.abs().sum() > 0
    assert (video.grad[0, 2] == 0).all()  # the masked token gets no gradient


def test_one_vlm_pass_per_inference_call(build_tiny, make_batch):
    model, batch = build_tiny(num_inference_steps=4), make_batch()
    eagle = model.backbone.eagle_model
    calls = {"vision": 0, "llm": 0, "dit": 0}

    def counter(name):
        def hook(*_):
            calls[name] += 1

        return hook

    handles = [
        eagle.vision_model.register_forward_hook(counter("vision")),
        eagle.language_model.register_forward_hook(counter("llm")),
        model.action_head.model.register_forward_hook(counter("dit")),
    ]
    try:
        with torch.no_grad():
            actions = model.predict_actions(
                batch.images,
                batch.instructions,
                batch.state,
                batch.embodiment_id,
                action_dim=7,
                hooks=HookInputs(video_tokens=_tokens(2, 3, 1), query_tokens=_tokens(2, 2, 2)),
            )
    finally:
        for handle in handles:
            handle.remove()
    assert actions.shape == (2, 16, 7)
    assert calls == {"vision": 1, "llm": 1, "dit": 4}


def test_sample_actions_reuses_the_given_vl_output(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    with torch.no_grad():
        vl = model.encode(batch.images, batch.instructions)
        calls = []
        handle = model.backbone.eagle_model.language_model.register_forward_hook(lambda *_: calls.append(1))
        try:
            for steps in (1, 4, 8):
                model.sample_actions(vl, batch.state, batch.embodiment_id, 7, num_steps=steps)
        finally:
            handle.remove()
    assert calls == []


def test_hook_token_width_is_checked(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    with pytest.raises(ValueError, match="video_tokens must be"):
        model.encode(batch.images, batch.instructions, HookInputs(video_tokens=torch.zeros(2, 3, D + 1)))
    with pytest.raises(ValueError, match="query_mask must be"):
        model.encode(
            batch.images,
            batch.instructions,
            HookInputs(query_tokens=torch.zeros(2, 3, D), query_mask=torch.ones(2, 4, dtype=torch.bool)),
        )


def test_eager_attention_matches_sdpa(build_tiny, make_batch):
    batch = make_batch()
    hooks = HookInputs(
        video_tokens=_tokens(2, 3, 1),
        video_mask=torch.tensor([[True, False, True]] * 2),
        query_tokens=_tokens(2, 2, 2),
    )
    instructions = [batch.instructions[0], "a much longer instruction for left padding"]
    sdpa = _actions(build_tiny(), batch, hooks, instructions=instructions)
    eager = _actions(build_tiny(attn_implementation="eager"), batch, hooks, instructions=instructions)
    torch.testing.assert_close(eager, sdpa, atol=1e-5, rtol=0)
