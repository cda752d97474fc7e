"""Numerical parity of ``backbones/gr00t_n15`` with the reference GR00T N1.5 (lerobot 0.4.4's vendored code).

Optional (marker ``parity``): it needs a separate virtual environment with lerobot 0.4.4 and torch < 2.11,
made by ``bash scripts/setup_parity_env.sh``, and is skipped unless ``DCVLA_PARITY_VENV`` points at it. The
reference script ``scripts/parity/reference_gr00t_n15.py`` runs in that environment (a subprocess), writes
the reference weights, inputs and per-module outputs, and these tests load the weights into our modules
(official key names, no renaming), feed the same inputs and compare every output at fp32 tolerance.
See ``docs/parity.md``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import torch
from safetensors.torch import load_file
from torch import nn

from backbones.gr00t_n15.action_head import FlowmatchingActionHead, sample_tau
from backbones.gr00t_n15.config import Gr00tN15Config
from backbones.gr00t_n15.dims import PRESETS, Gr00tN15Dims
from backbones.gr00t_n15.model import Gr00tN15
from backbones.gr00t_n15.pretrained import load_official_weights
from backbones.gr00t_n15.vlm import preprocess_images
from framework.core.hooks import BackboneOutput

pytestmark = pytest.mark.parity

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "parity" / "reference_gr00t_n15.py"
VENV_VAR = "DCVLA_PARITY_VENV"
ATOL = 1e-5
RTOL = 1e-5


# ---------------------------------------------------------------------------------------------------------
# The reference run
# ---------------------------------------------------------------------------------------------------------
@dataclass
class Reference:
    """What the reference script wrote."""

    out: Path
    tensors: dict[str, torch.Tensor]
    meta: dict[str, Any]

    def get(self, case: str, group: str, name: str) -> torch.Tensor:
        """``{case}/{group}/{name}``."""
        return self.tensors[f"{case}/{group}/{name}"]

    def state_dict(self, case: str) -> dict[str, torch.Tensor]:
        """The reference parameters of ``case`` (official key names)."""
        prefix = f"{case}/state_dict/"
        return {k.removeprefix(prefix): v for k, v in self.tensors.items() if k.startswith(prefix)}

    def outputs(self, case: str, tag: str) -> dict[str, torch.Tensor]:
        """Hooked module outputs ``{module: tensor}`` of ``case`` under ``tag``."""
        prefix = f"{case}/outputs/{tag}/"
        return {
            k.removeprefix(prefix): v
            for k, v in self.tensors.items()
            if k.startswith(prefix) and k.removeprefix(prefix).startswith(("backbone.", "action_head."))
        }


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Reference:
    """Run the reference script in the parity venv once per module."""
    venv = os.environ.get(VENV_VAR)
    if not venv:
        pytest.skip(
            f"{VENV_VAR} is not set: run `bash scripts/setup_parity_env.sh`, then "
            f"`{VENV_VAR}=<venv> python -m pytest -m parity tests/backbones/test_gr00t_parity.py`"
        )
    python = Path(venv) / "bin" / "python"
    if not python.is_file():
        pytest.skip(f"{VENV_VAR}={venv} has no bin/python: create it with `bash scripts/setup_parity_env.sh`")
    out = tmp_path_factory.mktemp("gr00t-parity")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["HF_HUB_OFFLINE"] = "1"
    done = subprocess.run(
        [str(python), str(SCRIPT), "--out", str(out)],
        cwd=out,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    if done.returncode != 0:
        pytest.fail(
            f"reference script failed ({done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-5000:]}"
        )
    tensors = load_file(str(out / "reference.safetensors"))
    meta = json.loads((out / "reference.json").read_text())
    return Reference(out=out, tensors=tensors, meta=meta)


# ---------------------------------------------------------------------------------------------------------
# Comparison helpers
# ---------------------------------------------------------------------------------------------------------
DIFFS: dict[str, float] = {}


@pytest.fixture(scope="module", autouse=True)
def _diff_table() -> Iterator[None]:
    """Print the largest absolute difference of every compared quantity after the module's tests."""
    yield
    if DIFFS:
        width = max(len(k) for k in DIFFS)
        print("\nGR00T N1.5 parity: max |ours - reference|")
        for name, value in sorted(DIFFS.items()):
            print(f"  {name:<{width}}  {value:.3e}")


def assert_match(name: str, ours: torch.Tensor, ref: torch.Tensor) -> None:
    """Assert ``ours`` equals ``ref`` at fp32 tolerance and record the max abs difference under ``name``."""
    assert ours.shape == ref.shape, f"{name}: shape {tuple(ours.shape)} vs reference {tuple(ref.shape)}"
    diff = (ours.detach().double() - ref.double()).abs().max().item() if ref.numel() else 0.0
    DIFFS[name] = max(diff, DIFFS.get(name, 0.0))
    torch.testing.assert_close(
        ours.detach().float(), ref.float(), atol=ATOL, rtol=RTOL, msg=lambda m: f"{name}: {m}"
    )


def _tensor_of(output: Any) -> torch.Tensor:
    if isinstance(output, torch.Tensor):
        return output
    if hasattr(output, "last_hidden_state"):
        return output.last_hidden_state
    return output[0]


@contextmanager
def capture(
    root: nn.Module, names: list[str], store: dict[str, torch.Tensor], tag: Callable[[], str]
) -> Iterator[None]:
    """Record each named submodule's output into ``store[f"{tag()}/{name}"]`` (the reference's names)."""
    modules = dict(root.named_modules())
    missing = [n for n in names if n not in modules]
    assert not missing, f"modules of the reference missing here: {missing}"
    handles = []
    for name in names:

        def hook(_module: nn.Module, _args: Any, output: Any, name: str = name) -> None:
            store[f"{tag()}/{name}"] = _tensor_of(output).detach().clone()

        handles.append(modules[name].register_forward_hook(hook))
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()


def compare_modules(
    label: str, ours: dict[str, torch.Tensor], ref: dict[str, torch.Tensor], tag: str
) -> None:
    """Compare every hooked module output recorded under ``tag``."""
    names = sorted(ref)
    assert names, f"no reference outputs under {tag}"
    for name in names:
        key = f"{tag}/{name}"
        assert key in ours, f"{label}: {name} did not run under {tag}"
        assert_match(f"{label} {key}", ours[key], ref[name])


def empty_vl(phi: torch.Tensor, mask: torch.Tensor) -> BackboneOutput:
    """A ``BackboneOutput`` with only ``phi`` (no video or query tokens)."""
    batch = phi.shape[0]
    none = phi.new_zeros(batch, 0, phi.shape[-1])
    no_mask = torch.zeros(batch, 0, dtype=torch.bool)
    return BackboneOutput(phi=phi, phi_mask=mask.bool(), psi=none, psi_mask=no_mask, z=none, z_mask=no_mask)


def dims_from_cfg(cfg: dict[str, Any], base: Gr00tN15Dims) -> Gr00tN15Dims:
    """Our dimensions for an official ``action_head_cfg`` (VLM fields from ``base``)."""
    dit, vl = cfg["diffusion_model_cfg"], cfg["vl_self_attention_cfg"]
    return dataclasses.replace(
        base,
        llm_hidden=cfg["backbone_embedding_dim"],
        input_embedding_dim=cfg["input_embedding_dim"],
        action_hidden_size=cfg["hidden_size"],
        dit_layers=dit["num_layers"],
        dit_heads=dit["num_attention_heads"],
        dit_head_dim=dit["attention_head_dim"],
        vl_layers=vl["num_layers"],
        vl_heads=vl["num_attention_heads"],
        vl_head_dim=vl["attention_head_dim"],
        num_future_tokens=cfg["num_target_vision_tokens"],
        max_seq_len=cfg["max_seq_len"],
        max_num_embodiments=cfg["max_num_embodiments"],
    )


class StepCounter:
    """Tags hooked outputs ``sample/step{k}``; ``k`` advances after each ``action_decoder`` call."""

    def __init__(self) -> None:
        self.step = 0

    def tag(self) -> str:
        """The current tag."""
        return f"sample/step{self.step}"

    def __call__(self, *_args: Any) -> None:
        self.step += 1


def tiny_model(reference: Reference, mask_vl_padding: bool) -> Gr00tN15:
    """Our tiny model with the reference weights, loaded by our own official-checkpoint loader."""
    cfg = reference.meta["cases"]["tiny"]["action_head_cfg"]
    model = Gr00tN15Config(
        size="tiny",
        mask_vl_padding=mask_vl_padding,
        max_state_dim=cfg["max_state_dim"],
        max_action_dim=cfg["max_action_dim"],
        action_horizon=cfg["action_horizon"],
        num_inference_steps=reference.meta["num_steps"],
    ).build()
    report = load_official_weights(model, reference.out / "checkpoint", strict=True)
    assert report.ok, str(report)
    return model.eval()


# ---------------------------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------------------------
def test_official_keys_load_without_renaming(reference: Reference) -> None:
    """Every reference key loads into our model under its own name; only the unused heads are ignored."""
    model = Gr00tN15Config(size="tiny", max_state_dim=64, max_action_dim=32).build()
    report = load_official_weights(model, reference.out / "checkpoint", strict=True)
    ref_state = reference.state_dict("tiny")
    assert report.ok and not report.unexpected and not report.mismatched and not report.missing
    assert sorted(report.ignored) == sorted(
        k for k in ref_state if ".lm_head." in k or ".vision_model.vision_model.head." in k
    )
    assert report.loaded == len(ref_state) - len(report.ignored) == len(model.state_dict())
    ours = model.state_dict()
    for key, value in ref_state.items():
        if key not in report.ignored:
            assert torch.equal(ours[key], value), key

    head = FlowmatchingActionHead(
        dims_from_cfg(reference.meta["cases"]["deep"]["action_head_cfg"], PRESETS["tiny"]), 20, 12, False
    )
    deep = {k.removeprefix("action_head."): v for k, v in reference.state_dict("deep").items()}
    head.load_state_dict(deep, strict=True)


def test_eagle_backbone_matches(reference: Reference) -> None:
    """SigLIP + pixel shuffle + mlp1 + truncated Qwen3 (select_layer) equal the vendored Eagle 2.5 model."""
    model = tiny_model(reference, mask_vl_padding=False)
    eagle = model.backbone.eagle_model
    get = lambda name: reference.get("tiny", "inputs", name)  # noqa: E731
    images, input_ids, mask = get("images"), get("input_ids"), get("attention_mask").bool()
    with torch.no_grad():
        pixels = preprocess_images(images.flatten(0, 1), model.image_size, torch.float32)
        assert_match("backbone pixel_values", pixels, get("pixel_values"))
        ours: dict[str, torch.Tensor] = {}
        names = reference.meta["cases"]["tiny"]["backbone_modules"]
        with capture(model, names, ours, lambda: "backbone"):
            image_tokens = eagle.extract_feature(pixels)

        def features(ids: torch.Tensor, attention: torch.Tensor) -> torch.Tensor:
            embeds = eagle.language_model.get_input_embeddings()(ids)
            slots = (ids == reference.meta["image_token_index"])[..., None]
            embeds = model.backbone.eagle_linear(embeds.masked_scatter(slots, image_tokens))
            return eagle.run_llm(embeds, attention)

        compare_modules("tiny", ours, reference.outputs("tiny", "backbone"), "backbone")
        assert_match(
            "backbone features",
            features(input_ids, mask),
            reference.get("tiny", "outputs", "backbone/features"),
        )
        padded_mask = get("attention_mask_padded").bool()
        ours_padded = features(get("input_ids_padded"), padded_mask)
        ref_padded = reference.get("tiny", "outputs", "backbone_padded/features")
        # Left padding: equal at real tokens (RoPE is relative); ours are exactly zero at padding.
        assert_match(
            "backbone features (left-padded, real tokens)", ours_padded[padded_mask], ref_padded[padded_mask]
        )
        assert torch.count_nonzero(ours_padded[~padded_mask]) == 0


@pytest.mark.parametrize("mask_vl_padding", [False, True], ids=["unmasked", "masked-no-padding"])
def test_tiny_action_head_training_forward(reference: Reference, mask_vl_padding: bool) -> None:
    """Loss and every module output of the training forward at fixed noise and flow time."""
    model = tiny_model(reference, mask_vl_padding)
    get = lambda name: reference.get("tiny", "inputs", name)  # noqa: E731
    features = reference.get("tiny", "outputs", "backbone/features")
    vl = empty_vl(features, get("attention_mask"))
    state_dim, action_dim = int(get("state_dim")), int(get("action_dim"))
    seed = reference.meta["noise_seed"]
    # Our loss draws noise then times from the generator; the reference got exactly these.
    regen = torch.Generator().manual_seed(seed)
    assert torch.equal(torch.randn(get("noise").shape, generator=regen), get("noise"))
    assert torch.equal(sample_tau(features.shape[0], torch.device("cpu"), regen), get("tau"))

    ours: dict[str, torch.Tensor] = {}
    names = reference.meta["cases"]["tiny"]["head_modules"]
    label = f"tiny[{'masked' if mask_vl_padding else 'unmasked'}]"
    with torch.no_grad(), capture(model, names, ours, lambda: "train"):
        loss = model.action_loss(
            vl,
            get("state")[:, 0, :state_dim],
            get("actions")[..., :action_dim],
            get("action_is_pad"),
            get("embodiment_id"),
            generator=torch.Generator().manual_seed(seed),
        )
    compare_modules(label, ours, reference.outputs("tiny", "train"), "train")
    assert_match(f"{label} train/loss", loss.reshape(1), reference.get("tiny", "outputs", "train/loss"))

    # The velocity prediction for given (x_t, t), through our public pieces.
    head = model.action_head
    with torch.no_grad():
        tokens, key_mask = head.process_vl(features, vl.mask)
        state_features = head.state_encoder(get("state"), get("embodiment_id"))
        velocity = head.velocity(
            tokens,
            key_mask,
            state_features,
            reference.get("tiny", "outputs", "train/noisy_actions"),
            reference.get("tiny", "outputs", "train/t_discretized"),
            get("embodiment_id"),
        )
    assert_match(
        f"{label} velocity(x_t, t)", velocity, reference.get("tiny", "outputs", "train/pred_velocity")
    )


@pytest.mark.parametrize("mask_vl_padding", [False, True], ids=["unmasked", "masked-no-padding"])
def test_tiny_euler_sampling(reference: Reference, mask_vl_padding: bool) -> None:
    """K = 4 Euler steps from a fixed noise: every step's module outputs and the final actions."""
    model = tiny_model(reference, mask_vl_padding)
    get = lambda name: reference.get("tiny", "inputs", name)  # noqa: E731
    vl = empty_vl(reference.get("tiny", "outputs", "backbone/features"), get("attention_mask"))
    state_dim = int(get("state_dim"))
    ours: dict[str, torch.Tensor] = {}
    counter = StepCounter()
    label = f"tiny[{'masked' if mask_vl_padding else 'unmasked'}]"
    with torch.no_grad(), capture(model, reference.meta["cases"]["tiny"]["head_modules"], ours, counter.tag):
        handle = model.action_head.action_decoder.register_forward_hook(counter)
        try:
            actions = model.sample_actions(
                vl,
                get("state")[:, 0, :state_dim],
                get("embodiment_id"),
                action_dim=model.config.max_action_dim,
                num_steps=reference.meta["num_steps"],
                noise=get("sample_noise"),
            )
        finally:
            handle.remove()
    assert counter.step == reference.meta["num_steps"]
    for k in range(counter.step):
        compare_modules(label, ours, reference.outputs("tiny", f"sample/step{k}"), f"sample/step{k}")
    assert_match(
        f"{label} sample/action_pred", actions, reference.get("tiny", "outputs", "sample/action_pred")
    )


def test_tiny_padded_batch_with_the_official_defaults(reference: Reference) -> None:
    """A left-padded prompt and padded horizon steps: with ``pretrained`` our defaults train as the official.

    The reference head gets the LLM states of the padded prompt (padding included, unmasked) and an
    action mask over the whole horizon; ours gets the same features, ``action_is_pad`` with row 2's last
    steps flagged, and the defaults that ``pretrained`` selects (no VL mask, padded steps kept).
    """
    cfg = reference.meta["cases"]["tiny"]["action_head_cfg"]
    config = Gr00tN15Config(
        size="tiny",
        pretrained=str(reference.out / "checkpoint"),
        strict_load=True,
        max_state_dim=cfg["max_state_dim"],
        max_action_dim=cfg["max_action_dim"],
        action_horizon=cfg["action_horizon"],
        num_inference_steps=reference.meta["num_steps"],
    )
    assert not config.vl_padding_masked() and not config.padded_steps_masked()
    model = config.build().eval()
    get = lambda name: reference.get("tiny", "inputs", name)  # noqa: E731
    features = reference.get("tiny", "outputs", "backbone_padded/features")
    vl = empty_vl(features, get("attention_mask_padded"))
    assert get("action_is_pad").any() and not vl.mask.all()
    state_dim, action_dim = int(get("state_dim")), int(get("action_dim"))
    ours: dict[str, torch.Tensor] = {}
    names = reference.meta["cases"]["tiny"]["head_modules"]
    with torch.no_grad(), capture(model, names, ours, lambda: "padded/train"):
        loss = model.action_loss(
            vl,
            get("state")[:, 0, :state_dim],
            get("actions")[..., :action_dim],
            get("action_is_pad"),
            get("embodiment_id"),
            generator=torch.Generator().manual_seed(reference.meta["noise_seed"]),
        )
    compare_modules("tiny[padded]", ours, reference.outputs("tiny", "padded/train"), "padded/train")
    assert_match(
        "tiny[padded] train/loss", loss.reshape(1), reference.get("tiny", "outputs", "padded/train/loss")
    )
    with torch.no_grad():
        actions = model.sample_actions(
            vl,
            get("state")[:, 0, :state_dim],
            get("embodiment_id"),
            action_dim=model.config.max_action_dim,
            num_steps=reference.meta["num_steps"],
            noise=get("sample_noise"),
        )
    assert_match(
        "tiny[padded] sample/action_pred",
        actions,
        reference.get("tiny", "outputs", "padded/sample/action_pred"),
    )


def test_end_to_end_from_images(reference: Reference) -> None:
    """Our own VLM features feed our action expert: the sampled chunk equals the reference's."""
    model = tiny_model(reference, mask_vl_padding=False)
    eagle = model.backbone.eagle_model
    get = lambda name: reference.get("tiny", "inputs", name)  # noqa: E731
    with torch.no_grad():
        pixels = preprocess_images(get("images").flatten(0, 1), model.image_size, torch.float32)
        ids, mask = get("input_ids"), get("attention_mask").bool()
        embeds = eagle.language_model.get_input_embeddings()(ids)
        slots = (ids == reference.meta["image_token_index"])[..., None]
        embeds = embeds.masked_scatter(slots, eagle.extract_feature(pixels))
        vl = empty_vl(eagle.run_llm(model.backbone.eagle_linear(embeds), mask), mask)
        actions = model.sample_actions(
            vl,
            get("state")[:, 0, : int(get("state_dim"))],
            get("embodiment_id"),
            action_dim=model.config.max_action_dim,
            num_steps=reference.meta["num_steps"],
            noise=get("sample_noise"),
        )
    assert_match(
        "tiny end-to-end action_pred", actions, reference.get("tiny", "outputs", "sample/action_pred")
    )


def test_deep_action_head(reference: Reference) -> None:
    """4 DiT blocks (cross/self interleaved), 2 VL blocks, all widths different, one embodiment id."""
    cfg = reference.meta["cases"]["deep"]["action_head_cfg"]
    holder = nn.Module()
    holder.action_head = FlowmatchingActionHead(
        dims_from_cfg(cfg, PRESETS["tiny"]),
        cfg["max_state_dim"],
        cfg["max_action_dim"],
        mask_vl_padding=False,
    )
    state = {k.removeprefix("action_head."): v for k, v in reference.state_dict("deep").items()}
    holder.action_head.load_state_dict(state, strict=True)
    head = holder.action_head.eval()
    get = lambda name: reference.get("deep", "inputs", name)  # noqa: E731
    names = reference.meta["cases"]["deep"]["head_modules"]
    ours: dict[str, torch.Tensor] = {}
    with torch.no_grad(), capture(holder, names, ours, lambda: "train"):
        loss = head.loss(
            get("features"),
            get("attention_mask").bool(),
            get("state"),
            get("actions"),
            get("action_mask"),
            get("embodiment_id"),
            generator=torch.Generator().manual_seed(reference.meta["noise_seed"]),
        )
    compare_modules("deep", ours, reference.outputs("deep", "train"), "train")
    assert_match("deep train/loss", loss.reshape(1), reference.get("deep", "outputs", "train/loss"))

    counter = StepCounter()
    ours = {}
    with torch.no_grad(), capture(holder, names, ours, counter.tag):
        handle = head.action_decoder.register_forward_hook(counter)
        try:
            actions = head.sample(
                get("features"),
                get("attention_mask").bool(),
                get("state"),
                get("embodiment_id"),
                cfg["action_horizon"],
                reference.meta["num_steps"],
                noise=get("sample_noise"),
            )
        finally:
            handle.remove()
    for k in range(counter.step):
        compare_modules("deep", ours, reference.outputs("deep", f"sample/step{k}"), f"sample/step{k}")
    assert_match("deep sample/action_pred", actions, reference.get("deep", "outputs", "sample/action_pred"))


def test_flow_time_distribution(reference: Reference) -> None:
    """Our inverse-CDF ``tau`` is distributed as the reference's ``Beta(1.5, 1)`` time (two-sample KS)."""
    ref = reference.tensors["beta_times"].double().sort().values
    ours = (
        sample_tau(ref.numel(), torch.device("cpu"), torch.Generator().manual_seed(11)).double().sort().values
    )
    grid = torch.cat([ref, ours]).sort().values
    cdf_ref = torch.searchsorted(ref, grid, right=True).double() / ref.numel()
    cdf_ours = torch.searchsorted(ours, grid, right=True).double() / ours.numel()
    ks = (cdf_ref - cdf_ours).abs().max().item()
    DIFFS["flow time KS statistic (20k vs 20k)"] = ks
    assert ks < 0.025, ks  # 0.0195 is the 0.1% critical value at n = m = 20000
    assert ref.min() >= -0.001 - 1e-6 and ref.max() <= 1.0 + 1e-6
    assert ours.min() >= -0.001 - 1e-6 and ours.max() <= 1.0 + 1e-6
