"""Weights named by Hugging Face Hub id, resolved offline in a cache laid out as the hub lays it out."""

from __future__ import annotations

from pathlib import Path

import pytest
from huggingface_hub import constants

from backbones.gr00t_n15.config import Gr00tN15Config
from backbones.gr00t_n15.pretrained import save_official_checkpoint
from backbones.hub import resolve_pretrained
from backbones.text import siglip
from backbones.video import encoders
from framework.core.errors import InvalidInputError

COMMIT = "0123456789abcdef0123456789abcdef01234567"


@pytest.fixture
def hub_cache(tmp_path, monkeypatch) -> Path:
    """An empty offline Hugging Face cache (``$HF_HUB_CACHE``) under ``tmp_path``."""
    cache = tmp_path / "hub"
    cache.mkdir()
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(cache))
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    return cache


def _snapshot(cache: Path, repo_id: str) -> Path:
    """``models--owner--name/refs/main`` -> COMMIT and its ``snapshots/COMMIT`` dir (the hub's layout)."""
    repo = cache / ("models--" + repo_id.replace("/", "--"))
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(COMMIT)
    snapshot = repo / "snapshots" / COMMIT
    snapshot.mkdir(parents=True)
    return snapshot


def test_gr00t_pretrained_accepts_a_cached_hub_id(hub_cache, build_tiny):
    source = build_tiny(seed=3)
    save_official_checkpoint(source, _snapshot(hub_cache, "nvidia/GR00T-N1.5-3B"))
    model = Gr00tN15Config(size="tiny", pretrained="nvidia/GR00T-N1.5-3B").build()
    state = model.state_dict()
    assert all(state[k].equal(v) for k, v in source.state_dict().items())


def test_an_uncached_id_offline_names_the_id_and_the_download(hub_cache):
    config = Gr00tN15Config(size="tiny", pretrained="nvidia/GR00T-N1.5-3B")
    with pytest.raises(InvalidInputError) as error:
        config.build()
    message = str(error.value)
    assert "backbone.pretrained" in message and "'nvidia/GR00T-N1.5-3B'" in message
    assert "huggingface-cli download nvidia/GR00T-N1.5-3B" in message and str(hub_cache) in message


def test_local_paths_win_and_missing_local_paths_are_not_hub_ids(hub_cache, tmp_path):
    assert resolve_pretrained(tmp_path, "x") == tmp_path
    with pytest.raises(InvalidInputError, match=r"x: '/models/nothing' not found"):
        resolve_pretrained("/models/nothing", "x")


def test_vjepa2_siglip_text_depth_anything_and_lapa_resolve_hub_ids(hub_cache):
    for repo_id in ("facebook/vjepa2-vitl-fpc64-256", "google/siglip-so400m-patch14-224"):
        snapshot = _snapshot(hub_cache, repo_id)
        (snapshot / "config.json").write_text("{}")
        (snapshot / "model.safetensors").write_bytes(b"")
    assert encoders._checkpoint_dir("facebook/vjepa2-vitl-fpc64-256").name == COMMIT
    assert siglip._checkpoint_dir("google/siglip-so400m-patch14-224").name == COMMIT
    depth = _snapshot(hub_cache, "depth-anything/Depth-Anything-V2-Small-hf")
    assert resolve_pretrained("depth-anything/Depth-Anything-V2-Small-hf", "depth_pretrained") == depth
    # A file of a repository (LAPA's LAQ weights, UniSkill's ISD weights): owner/name/path/in/repo.
    laq = _snapshot(hub_cache, "someone/lapa-laq") / "laq.safetensors"
    laq.write_bytes(b"")
    assert resolve_pretrained("someone/lapa-laq/laq.safetensors", "LAQ weights") == laq
    missing = r"LAQ weights: 'someone/lapa-laq/other\.pt'.* has no 'other\.pt'"
    with pytest.raises(InvalidInputError, match=missing):
        resolve_pretrained("someone/lapa-laq/other.pt", "LAQ weights")
    with pytest.raises(InvalidInputError, match=r"video encoder pretrained: 'facebook/absent'"):
        encoders._checkpoint_dir("facebook/absent")
