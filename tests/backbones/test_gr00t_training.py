"""Flow-matching training: masked loss, reproducible noise, freezing flags, overfitting a fixed batch."""

from __future__ import annotations

import pytest
import torch

from backbones.gr00t_n15.action_head import CategorySpecificLinear, sample_tau


def _loss(model, batch, generator=None, actions=None, action_is_pad=None, vl=None):
    vl = vl if vl is not None else model.encode(batch.images, batch.instructions)
    return model.action_loss(
        vl,
        batch.state,
        batch.actions if actions is None else actions,
        batch.action_is_pad if action_is_pad is None else action_is_pad,
        batch.embodiment_id,
        generator=generator,
    )


def test_loss_is_reproducible_from_the_generator(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    with torch.no_grad():
        vl = model.encode(batch.images, batch.instructions)
        a = _loss(model, batch, torch.Generator().manual_seed(5), vl=vl)
        b = _loss(model, batch, torch.Generator().manual_seed(5), vl=vl)
        c = _loss(model, batch, torch.Generator().manual_seed(6), vl=vl)
        torch.manual_seed(11)
        d = _loss(model, batch, vl=vl)
        torch.manual_seed(11)
        e = _loss(model, batch, vl=vl)
    assert a == b and a != c
    assert d == e  # without a generator: the global torch RNG


def test_sample_actions_is_reproducible_from_the_generator(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()
    with torch.no_grad():
        vl = model.encode(batch.images, batch.instructions)
        a = model.sample_actions(
            vl, batch.state, batch.embodiment_id, 7, generator=torch.Generator().manual_seed(1)
        )
        b = model.sample_actions(
            vl, batch.state, batch.embodiment_id, 7, generator=torch.Generator().manual_seed(1)
        )
        c = model.sample_actions(
            vl, batch.state, batch.embodiment_id, 7, generator=torch.Generator().manual_seed(2)
        )
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_flow_times_follow_the_official_distribution():
    tau = sample_tau(200_000, torch.device("cpu"), torch.Generator().manual_seed(0))
    assert tau.min() >= -0.001 - 1e-6 and tau.max() <= 1.0
    # u ~ Beta(1.5, 1): E[u] = 0.6, so E[tau] = (0.999 - 0.6) / 0.999.
    assert abs(tau.mean().item() - (0.999 - 0.6) / 0.999) < 0.005
    # P(u <= 0.5) = 0.5 ** 1.5
    u = 0.999 - 0.999 * tau
    assert abs((u <= 0.5).float().mean().item() - 0.5**1.5) < 0.005


def test_loss_is_the_mse_over_real_steps_and_real_dims(build_tiny, make_batch, monkeypatch):
    model, batch = build_tiny(), make_batch()
    is_pad = torch.zeros(2, 16, dtype=torch.bool)
    is_pad[0, 10:] = True
    # Replace the network's prediction by zeros: the loss is then the masked mean of target**2.
    monkeypatch.setattr(model.action_head, "velocity", lambda *args: torch.zeros(2, 16, 32))
    with torch.no_grad():
        vl = model.encode(batch.images, batch.instructions)
        loss = _loss(model, batch, torch.Generator().manual_seed(3), action_is_pad=is_pad, vl=vl)
    noise = torch.randn(2, 16, 32, generator=torch.Generator().manual_seed(3))  # the loss's first draw
    padded = torch.nn.functional.pad(batch.actions, (0, 32 - 7))
    mask = torch.zeros(2, 16, 32)
    mask[:, :, :7] = 1
    mask[0, 10:] = 0
    expected = ((padded - noise) ** 2 * mask).sum() / mask.sum()
    torch.testing.assert_close(loss, expected)
    assert mask.sum() == (16 + 10) * 7


def test_official_loss_keeps_padded_steps(build_tiny, make_batch, monkeypatch):
    # The official N1.5 action_mask covers the whole horizon (padded steps repeat the last action).
    model, batch = build_tiny(mask_padded_steps=False), make_batch()
    is_pad = torch.zeros(2, 16, dtype=torch.bool)
    is_pad[0, 10:] = True
    monkeypatch.setattr(model.action_head, "velocity", lambda *args: torch.zeros(2, 16, 32))
    with torch.no_grad():
        vl = model.encode(batch.images, batch.instructions)
        loss = _loss(model, batch, torch.Generator().manual_seed(3), action_is_pad=is_pad, vl=vl)
    noise = torch.randn(2, 16, 32, generator=torch.Generator().manual_seed(3))
    padded = torch.nn.functional.pad(batch.actions, (0, 32 - 7))
    expected = ((padded - noise)[..., :7] ** 2).mean()  # every step, real dims only
    torch.testing.assert_close(loss, expected)


def test_pretrained_weights_default_to_the_official_masking(tmp_path):
    from backbones.gr00t_n15.config import Gr00tN15Config

    ours = Gr00tN15Config(size="tiny")
    assert ours.vl_padding_masked() and ours.padded_steps_masked()
    official = Gr00tN15Config(size="tiny", pretrained=str(tmp_path))
    assert not official.vl_padding_masked() and not official.padded_steps_masked()
    chosen = Gr00tN15Config(
        size="tiny", pretrained=str(tmp_path), mask_vl_padding=True, mask_padded_steps=True
    )
    assert chosen.vl_padding_masked() and chosen.padded_steps_masked()


def test_category_specific_fast_path_matches_the_gather_path():
    layer = CategorySpecificLinear(32, 5, 3, init_std=None)
    with torch.no_grad():
        layer.b.normal_()
    x = torch.randn(4, 6, 5)
    ids = torch.full((4,), 7)
    fast = layer(x, ids)  # uniform ids on CPU: one matmul
    gathered = torch.bmm(x, layer.W[ids]) + layer.b[ids][:, None]
    torch.testing.assert_close(fast, gathered)
    mixed = torch.tensor([7, 1, 7, 31])
    torch.testing.assert_close(layer(x, mixed)[1], x[1] @ layer.W[1] + layer.b[1])


def _frozen_names(model):
    return {name for name, p in model.named_parameters() if not p.requires_grad}


@pytest.mark.parametrize(
    ("flag", "frozen_prefixes"),
    [
        ("tune_llm", ["backbone.eagle_model.language_model."]),
        ("tune_visual", ["backbone.eagle_model.vision_model.", "backbone.eagle_model.mlp1."]),
        (
            "tune_projector",
            [
                "action_head.state_encoder.",
                "action_head.action_encoder.",
                "action_head.action_decoder.",
                "action_head.position_embedding.",
            ],
        ),
        ("tune_diffusion_model", ["action_head.model."]),
    ],
)
def test_each_freezing_flag_freezes_exactly_its_modules(build_tiny, flag, frozen_prefixes):
    flags = {"tune_llm": True, "tune_visual": True, "tune_projector": True, "tune_diffusion_model": True}
    flags[flag] = False
    model = build_tiny(**flags)
    frozen = _frozen_names(model)
    expected = {n for n, _ in model.named_parameters() if any(n.startswith(p) for p in frozen_prefixes)}
    assert expected and frozen == expected
    model.train()
    frozen_modules = model.frozen_modules()
    assert frozen_modules and all(not m.training for m in frozen_modules)
    assert model.action_head.vl_self_attention.training and model.action_head.future_tokens.training


def test_default_flags_are_the_official_ones(build_tiny, make_batch):
    model, batch = build_tiny(), make_batch()  # tune_llm False, the rest True
    assert _frozen_names(model) == {
        n for n, _ in model.named_parameters() if n.startswith("backbone.eagle_model.language_model.")
    }
    model.train()
    _loss(model, batch).backward()
    for name, p in model.named_parameters():
        if name.startswith("backbone.eagle_model.language_model."):
            assert p.grad is None, name
    assert (
        model.backbone.eagle_model.vision_model.vision_model.embeddings.patch_embedding.weight.grad.abs().sum()
        > 0
    )
    assert model.action_head.future_tokens.weight.grad.abs().sum() > 0


def test_frozen_modules_stay_in_eval_mode_even_after_submodule_train(build_tiny, make_batch):
    model, batch = build_tiny(tune_diffusion_model=False, dropout=0.5), make_batch()
    model.train()
    model.action_head.model.train()  # e.g. a wrapper calling .train() on children
    _loss(model, batch, torch.Generator().manual_seed(0))
    assert not model.action_head.model.training  # forced back to eval by the forward


def test_overfits_a_fixed_tiny_batch(build_tiny, make_batch):
    torch.manual_seed(0)
    model = build_tiny(amplify=False)
    batch = make_batch(batch=2, views=1, hw=56, state_dim=5, action_dim=4)
    model.train()
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for _ in range(120):
        # The same noise and flow times every step: the loss of this batch must go to ~0.
        loss = _loss(model, batch, torch.Generator().manual_seed(0))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert all(torch.isfinite(torch.tensor(losses)))
    assert min(losses[-10:]) < losses[0] / 10, (losses[0], losses[-10:])


def _head_inputs(model, batch=2, seed=0):
    """VL tokens, mask, padded state and clean padded actions as the action head receives them."""
    gen = torch.Generator().manual_seed(seed)
    head, cfg = model.action_head, model.config
    width = head.vlln.normalized_shape[0] if hasattr(head, "vlln") else model.dims.llm_hidden
    vl = torch.randn(batch, 5, width, generator=gen)
    state = torch.randn(batch, 1, cfg.max_state_dim, generator=gen)
    actions = torch.rand(batch, cfg.action_horizon, cfg.max_action_dim, generator=gen) * 2 - 1
    return vl, torch.ones(batch, 5, dtype=torch.bool), state, actions, torch.zeros(batch, dtype=torch.long)


def test_flow_matching_regresses_the_velocity_from_noise_to_the_actions(build_tiny, monkeypatch):
    """Sign-sensitive, without the parity venv: GR00T N1.5's convention is x_tau = (1 - tau) noise + tau
    actions with the velocity target actions - noise. A velocity model that returns exactly that target has
    zero loss; one that returns the opposite sign has a large one."""
    model = build_tiny()
    head = model.action_head
    vl, mask, state, actions, emb = _head_inputs(model)
    replay = torch.Generator().manual_seed(9)  # the loss draws the noise, then tau, from its generator
    noise = torch.randn(actions.shape, generator=replay)
    tau = sample_tau(actions.shape[0], torch.device("cpu"), replay)[:, None, None]
    seen = {}

    def velocity(sign):
        def predict(tokens, key_mask, state_features, noisy, timestep, embodiment_id):
            seen["noisy"], seen["timestep"] = noisy, timestep
            return sign * (actions - noise)

        return predict

    with torch.no_grad():
        monkeypatch.setattr(head, "velocity", velocity(+1))
        right = head.loss(
            vl, mask, state, actions, torch.ones_like(actions), emb, torch.Generator().manual_seed(9)
        )
        torch.testing.assert_close(seen["noisy"], (1 - tau) * noise + tau * actions)
        assert torch.equal(seen["timestep"], (tau[:, 0, 0] * 1000).long())
        monkeypatch.setattr(head, "velocity", velocity(-1))
        wrong = head.loss(
            vl, mask, state, actions, torch.ones_like(actions), emb, torch.Generator().manual_seed(9)
        )
    assert right.item() < 1e-10
    assert wrong.item() == pytest.approx(4 * (actions - noise).pow(2).mean().item(), rel=1e-5)


def test_sampling_integrates_the_velocity_from_noise_to_the_actions(build_tiny, monkeypatch):
    """With the exact velocity of the straight path to known actions, (a - x) / (1 - t), K Euler steps from
    t = 0 land on the actions exactly; integrating the wrong way would not."""
    model = build_tiny()
    head = model.action_head
    vl, mask, state, actions, emb = _head_inputs(model)

    def exact(tokens, key_mask, state_features, noisy, timestep, embodiment_id, context_kv=None):
        t = (timestep.float() / 1000)[:, None, None]
        return (actions - noisy) / (1 - t)

    monkeypatch.setattr(head, "velocity", exact)
    noise = torch.randn(actions.shape, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        out = head.sample(vl, mask, state, emb, actions.shape[1], num_steps=4, noise=noise)
    torch.testing.assert_close(out, actions, atol=1e-5, rtol=0)
