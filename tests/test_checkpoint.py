"""Checkpoint I/O (lana_explain.model.checkpoint): round trip, digest, atomic save, every refusal."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from lana_explain.data.vocab import Vocabulary
from lana_explain.errors import CheckpointError
from lana_explain.model import (CONFIG_FILE, METADATA_FILE, VOCAB_FILE, WEIGHTS_FILE, LanaConfig, LanaModel,
                                checkpoint_digest, load_checkpoint, read_config, save_checkpoint)

WORDS = ["walk", "left", "right", "stop", "the", "stairs", "kitchen", "turn", "past", "door", "."]
DV = 16


def _vocab() -> Vocabulary:
    return Vocabulary(WORDS)


def _model(vocab: Vocabulary, seed: int = 0, **overrides) -> LanaModel:
    torch.manual_seed(seed)
    cfg = LanaConfig.tiny(len(vocab), view_dim=DV, d_model=32, n_heads=4, d_ff=64, **overrides)
    return LanaModel(cfg).eval()


@pytest.fixture()
def saved(tmp_path) -> tuple[Path, LanaModel, Vocabulary]:
    vocab = _vocab()
    model = _model(vocab)
    path = save_checkpoint(tmp_path / "ckpt", model, vocab,
                           {"recipe": "mt", "seed": 7, "training_steps": 12, "metrics": {"SR": 0.5}})
    return path, model, vocab


def _outputs(model: LanaModel) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(3)
    b, k, t = 2, 5, 3
    tokens = torch.tensor([[2, 4, 5, 6, 3], [2, 7, 8, 3, 0]])
    instr = model.encode_instruction(tokens)
    obs = model.embed_observation(torch.randn(b, k, DV, generator=g), torch.randn(b, k, 4, generator=g),
                                  torch.tensor([0, 1]))
    cand = torch.tensor([[True, False, True, False, False], [False, True, False, False, True]])
    omask = torch.ones(b, k, dtype=torch.bool)
    act = model.follow_step(instr.hidden, instr.mask, torch.zeros(b, 0, 32), torch.zeros(b, 0, dtype=torch.bool),
                            obs, omask, cand).logits
    r = model.route_state(torch.randn(b, DV, generator=g), torch.randn(b, 4, generator=g), torch.tensor([0, 1]),
                          obs, omask).state
    route = torch.stack([r, r * 0.5, -r], 1)
    rbar = model.encode_route(route, torch.ones(b, t, dtype=torch.bool)).hidden
    words = model.decode_words(tokens, rbar, torch.ones(b, t, dtype=torch.bool)).logits
    return [act, r, words]


def test_round_trip_is_bit_identical(saved):
    path, model, vocab = saved
    assert sorted(p.name for p in path.iterdir()) == sorted([WEIGHTS_FILE, CONFIG_FILE, VOCAB_FILE, METADATA_FILE])
    loaded, vocab2, meta = load_checkpoint(path)
    assert not loaded.training
    assert vocab2 == vocab
    assert loaded.config == model.config
    assert meta["recipe"] == "mt" and meta["seed"] == 7 and meta["metrics"] == {"SR": 0.5}
    assert meta["weights_sha256"] == checkpoint_digest(path)
    assert "package_version" in meta
    for a, b in zip(_outputs(model), _outputs(loaded)):
        assert torch.equal(a, b)
    for (n1, p1), (n2, p2) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert n1 == n2 and torch.equal(p1, p2) and p2.device.type == "cpu"
    # can be fine-tuned: everything but F^r's output bias (softmax-invariant, frozen by the model itself)
    frozen = {n for n, p in loaded.named_parameters() if not p.requires_grad}
    assert frozen == {"action_head.2.bias"} == {n for n, p in model.named_parameters() if not p.requires_grad}
    assert read_config(path) == model.config


def test_digest_identifies_weights(tmp_path, saved):
    path, model, vocab = saved
    digest = checkpoint_digest(path)
    assert len(digest) == 64 and int(digest, 16) >= 0
    again = save_checkpoint(tmp_path / "again", model, vocab, {"other": "metadata"})
    assert checkpoint_digest(again) == digest  # same weights, same digest
    other = save_checkpoint(tmp_path / "other", _model(vocab, seed=1), vocab, {})
    assert checkpoint_digest(other) != digest


def test_loading_never_unpickles(saved):
    path, _, _ = saved
    head = (path / WEIGHTS_FILE).read_bytes()[:8]
    header_len = int.from_bytes(head, "little")  # safetensors: u64 header size, then a JSON header
    header = json.loads((path / WEIGHTS_FILE).read_bytes()[8:8 + header_len])
    assert "word_embedding.embedding.weight" in header


def test_existing_directory_needs_overwrite(saved):
    path, model, vocab = saved
    with pytest.raises(CheckpointError, match="already exists"):
        save_checkpoint(path, model, vocab, {})
    other = _model(vocab, seed=5)
    save_checkpoint(path, other, vocab, {"v": 2}, overwrite=True)
    loaded, _, meta = load_checkpoint(path)
    assert meta["v"] == 2
    assert torch.equal(loaded.stop_token, other.stop_token)
    assert [p.name for p in path.parent.iterdir() if p.name.startswith(".")] == []


def test_failed_save_leaves_no_directory(tmp_path):
    vocab = _vocab()
    model = _model(vocab)
    target = tmp_path / "bad"
    with pytest.raises(CheckpointError, match="metadata"):
        save_checkpoint(target, model, vocab, {"not_json": object()})
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary directory left behind either
    with pytest.raises(CheckpointError, match="vocab_size"):
        save_checkpoint(target, model, Vocabulary(WORDS + ["extra"]), {})
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------- refusals

@pytest.mark.parametrize("name", [WEIGHTS_FILE, CONFIG_FILE, VOCAB_FILE, METADATA_FILE])
def test_missing_file(saved, name):
    path, _, _ = saved
    (path / name).unlink()
    with pytest.raises(CheckpointError, match=f"missing file {name}"):
        load_checkpoint(path)


def test_missing_directory(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nowhere")


@pytest.mark.parametrize("name", [CONFIG_FILE, VOCAB_FILE, METADATA_FILE])
def test_malformed_json(saved, name):
    path, _, _ = saved
    (path / name).write_text('{"format": "x",, }')
    with pytest.raises(CheckpointError, match=rf"{name}.*malformed JSON at line 1"):
        load_checkpoint(path)


def test_malformed_config_field(saved):
    path, _, _ = saved
    d = json.loads((path / CONFIG_FILE).read_text())
    d["n_heads"] = "four"
    (path / CONFIG_FILE).write_text(json.dumps(d))
    with pytest.raises(CheckpointError, match=rf"{CONFIG_FILE}.*'n_heads'"):
        load_checkpoint(path)
    del d["n_heads"]
    d["heads"] = 4
    (path / CONFIG_FILE).write_text(json.dumps(d))
    with pytest.raises(CheckpointError, match=rf"{CONFIG_FILE}.*'heads'"):
        load_checkpoint(path)


def test_malformed_vocab_field(saved):
    path, _, _ = saved
    (path / VOCAB_FILE).write_text(json.dumps({"itos": ["walk", "left"]}))
    with pytest.raises(CheckpointError, match=rf"{VOCAB_FILE}.*'itos'"):
        load_checkpoint(path)


def test_vocab_size_differs_from_vocabulary(saved):
    path, _, vocab = saved
    (path / VOCAB_FILE).write_text(json.dumps(Vocabulary(WORDS + ["extra", "words"]).to_dict()))
    with pytest.raises(CheckpointError, match=rf"'vocab_size' \({len(vocab)}\).*{len(vocab) + 2}"):
        load_checkpoint(path)


def _rewrite_weights(path: Path, edit) -> None:
    from safetensors.torch import load_file, save_file

    state = load_file(str(path / WEIGHTS_FILE))
    edit(state)
    save_file(state, str(path / WEIGHTS_FILE))


def test_tensor_shape_differs_from_config(saved):
    path, _, _ = saved
    _rewrite_weights(path, lambda s: s.__setitem__("route_decoder.layers.0.ffn.0.weight", torch.zeros(65, 32)))
    with pytest.raises(CheckpointError, match="sha256"):
        load_checkpoint(path)  # the digest in metadata.json catches any edit first
    with pytest.raises(CheckpointError,
                       match=r"'route_decoder\.layers\.0\.ffn\.0\.weight' has shape \(65, 32\).*expects \(64, 32\)"):
        load_checkpoint(path, verify_digest=False)


def test_config_differs_from_weights(saved):
    """A config.json edited to another size: the tensors no longer fit the configured model."""
    path, _, _ = saved
    d = json.loads((path / CONFIG_FILE).read_text())
    d["d_ff"] = 128
    (path / CONFIG_FILE).write_text(json.dumps(d))
    with pytest.raises(CheckpointError, match=r"has shape \(64, 32\).*expects \(128, 32\)"):
        load_checkpoint(path)


def test_missing_tensor(saved):
    path, _, _ = saved
    _rewrite_weights(path, lambda s: s.pop("stop_token"))
    with pytest.raises(CheckpointError, match="missing tensor.*stop_token"):
        load_checkpoint(path, verify_digest=False)


def test_unexpected_tensor(saved):
    path, _, _ = saved
    _rewrite_weights(path, lambda s: s.__setitem__("extra_head.weight", torch.zeros(3)))
    with pytest.raises(CheckpointError, match=r"unexpected tensor.*extra_head\.weight"):
        load_checkpoint(path, verify_digest=False)


def test_corrupt_weights_file(saved):
    path, _, _ = saved
    (path / WEIGHTS_FILE).write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match=WEIGHTS_FILE):
        load_checkpoint(path, verify_digest=False)


def test_metadata_must_be_an_object(saved):
    path, _, _ = saved
    (path / METADATA_FILE).write_text("[1, 2]")
    with pytest.raises(CheckpointError, match=rf"{METADATA_FILE}.*JSON object"):
        load_checkpoint(path)


def test_checkpoint_dir_copy_loads(tmp_path, saved):
    path, model, _ = saved
    copy = tmp_path / "copy"
    shutil.copytree(path, copy)
    assert checkpoint_digest(copy) == checkpoint_digest(path)
    loaded, _, _ = load_checkpoint(copy)
    assert torch.equal(loaded.word_embedding.embedding.weight, model.word_embedding.embedding.weight)
