"""Checkpoint I/O: a directory holding

    model.safetensors   the weights (safetensors: loading never unpickles code)
    config.json         LanaConfig.to_dict()
    vocab.json          Vocabulary.to_dict()
    metadata.json       the caller's free dict (recipe, world, seed, training steps, metrics, ...) plus
                        "package_version" (if the caller gave none) and "weights_sha256" (always written)

Saving writes into a temporary sibling directory and renames it into place, so a failure leaves
nothing half-written. Loading checks everything and raises CheckpointError naming the file, the field
or the tensor that differs.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import torch

from ..errors import CheckpointError, ConfigError, DataError
from ..files import apply_umask, as_path, atomic_dir, read_json
from ..data.vocab import Vocabulary
from .lana import LanaConfig, LanaModel

__all__ = ["save_checkpoint", "load_checkpoint", "checkpoint_digest", "read_config",
           "WEIGHTS_FILE", "CONFIG_FILE", "VOCAB_FILE", "METADATA_FILE"]

WEIGHTS_FILE, CONFIG_FILE, VOCAB_FILE, METADATA_FILE = "model.safetensors", "config.json", "vocab.json", "metadata.json"
_FILES = (WEIGHTS_FILE, CONFIG_FILE, VOCAB_FILE, METADATA_FILE)


def _package_version() -> str:
    from .. import __version__

    return __version__


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _write_json(path: Path, obj: Any, what: str) -> None:
    try:
        text = json.dumps(obj, indent=2, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{what} is not JSON-serializable: {exc}") from None
    with open(path, "w") as f:
        f.write(text + "\n")
        f.flush()
        os.fsync(f.fileno())


def save_checkpoint(path: str | os.PathLike, model: LanaModel, vocab: Vocabulary,
                    metadata: Optional[Mapping[str, Any]] = None, overwrite: bool = False) -> Path:
    """Write ``model`` (its config and weights), ``vocab`` and ``metadata`` to the directory ``path``.

    Atomic: files go to a temporary sibling directory renamed into place at the end; on any failure
    that directory is removed and ``path`` is untouched. An existing ``path`` is refused unless
    ``overwrite=True``. Returns the path.
    """
    from safetensors.torch import save_file

    path = as_path(path, "checkpoint directory", CheckpointError)
    if not isinstance(model, LanaModel):
        raise CheckpointError(f"{path}: expected a LanaModel, got {type(model).__name__}")
    config = model.config
    if config.vocab_size != len(vocab):
        raise CheckpointError(f"{path}: config field 'vocab_size' ({config.vocab_size}) differs from the "
                              f"vocabulary's size ({len(vocab)})")
    if path.exists() and not overwrite:
        raise CheckpointError(f"{path}: already exists (pass overwrite=True to replace it)")
    meta = dict(metadata or {})
    meta.setdefault("package_version", _package_version())

    old: Optional[Path] = None
    with atomic_dir(path) as tmp:   # 0777 less the umask, like mkdir; removed on failure
        state = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
        bad = next((k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()), None)
        if bad is not None:
            raise CheckpointError(f"{path}: tensor {bad!r} holds NaN or inf; refusing to save a broken model")
        save_file(state, str(tmp / WEIGHTS_FILE), metadata={"format": "pt"})
        apply_umask(tmp / WEIGHTS_FILE)   # safetensors writes 0600
        meta["weights_sha256"] = _sha256(tmp / WEIGHTS_FILE)   # always written, whatever the caller gave
        _write_json(tmp / CONFIG_FILE, config.to_dict(), "config")
        _write_json(tmp / VOCAB_FILE, vocab.to_dict(), "vocabulary")
        _write_json(tmp / METADATA_FILE, meta, "metadata")
        try:
            if path.exists():
                old = path.with_name(f".{path.name}.{os.getpid()}.old")
                os.replace(path, old)
            os.replace(tmp, path)
        except BaseException:
            if old is not None and old.exists() and not path.exists():
                os.replace(old, path)
            raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return path


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: missing file {path.name}")
    return read_json(path, path.name, CheckpointError)


def read_config(path: str | os.PathLike) -> LanaConfig:
    """The LanaConfig of the checkpoint directory ``path`` (without loading weights)."""
    path = as_path(path, "checkpoint directory", CheckpointError)
    if not path.is_dir():
        raise CheckpointError(f"{path}: checkpoint directory not found")
    file = path / CONFIG_FILE
    try:
        return LanaConfig.from_dict(_read_json(file), source=str(file))
    except ConfigError as exc:
        raise CheckpointError(str(exc)) from None


def checkpoint_digest(path: str | os.PathLike) -> str:
    """sha256 (hex) of the checkpoint's model.safetensors: identifies the weights."""
    file = as_path(path, "checkpoint directory", CheckpointError) / WEIGHTS_FILE
    if not file.is_file():
        raise CheckpointError(f"{file}: missing file {WEIGHTS_FILE}")
    return _sha256(file)


_FLOAT_DTYPES = {"F16", "BF16", "F32", "F64"}


def _check_header(header: Mapping[str, tuple[tuple, str]], reference: Mapping[str, torch.Tensor],
                  weights_file: Path) -> None:
    """The safetensors header's tensors against the configured model's: the same names, shapes, float dtypes."""
    missing = sorted(set(reference) - set(header))
    unexpected = sorted(set(header) - set(reference))
    if missing:
        raise CheckpointError(f"{weights_file}: missing tensor(s) {', '.join(missing[:5])}"
                              + (f" and {len(missing) - 5} more" if len(missing) > 5 else ""))
    if unexpected:
        raise CheckpointError(f"{weights_file}: unexpected tensor(s) {', '.join(unexpected[:5])}"
                              + (f" and {len(unexpected) - 5} more" if len(unexpected) > 5 else ""))
    for name, ref in reference.items():
        shape, dtype = header[name]
        if shape != tuple(ref.shape):
            raise CheckpointError(f"{weights_file}: tensor {name!r} has shape {shape}, "
                                  f"but the model of {CONFIG_FILE} expects {tuple(ref.shape)}")
        if dtype not in _FLOAT_DTYPES:
            raise CheckpointError(f"{weights_file}: tensor {name!r} has dtype {dtype}, expected {ref.dtype}")


def load_checkpoint(path: str | os.PathLike, device: str | torch.device = "cpu",
                    verify_digest: bool = True,
                    require_metadata: Sequence[str] = ()) -> tuple[LanaModel, Vocabulary, dict]:
    """Load a checkpoint directory: returns (model in eval mode, vocabulary, metadata dict).

    Raises CheckpointError naming what is wrong: a missing file, malformed JSON (file, line / field),
    a config whose vocab_size differs from the vocabulary, missing or unexpected tensors, a tensor
    whose shape differs from the configured model's, a tensor holding NaN or inf, metadata.json
    fields of the wrong type (`schema.METADATA`), a field of ``require_metadata`` that is absent (resume
    asks for "train_config" and "training_steps"), or weights whose sha256 differs from metadata.json's
    "weights_sha256" (checked whenever present, unless ``verify_digest=False``; `save_checkpoint` always
    writes it). The config's sizes are bounded (`LanaConfig`) before the model is built.
    """
    from safetensors import SafetensorError, safe_open

    from ..schema import METADATA, validate

    path = as_path(path, "checkpoint directory", CheckpointError)
    if not path.is_dir():
        raise CheckpointError(f"{path}: checkpoint directory not found")
    for name in _FILES:
        if not (path / name).is_file():
            raise CheckpointError(f"{path / name}: missing file {name}")

    config = read_config(path)
    vocab_file = path / VOCAB_FILE
    try:
        vocab = Vocabulary.from_dict(_read_json(vocab_file), source=str(vocab_file))
    except DataError as exc:
        raise CheckpointError(str(exc)) from None
    if config.vocab_size != len(vocab):
        raise CheckpointError(f"{path / CONFIG_FILE}: field 'vocab_size' ({config.vocab_size}) differs from "
                              f"{VOCAB_FILE}'s {len(vocab)} words")
    meta_file = path / METADATA_FILE
    metadata = _read_json(meta_file)
    if not isinstance(metadata, dict):
        raise CheckpointError(f"{meta_file}: expected a JSON object, got {type(metadata).__name__}")
    validate(METADATA, metadata, str(meta_file), CheckpointError)
    for name in require_metadata:
        if name not in metadata:
            raise CheckpointError(f"{meta_file}: no field {name!r} (needed here; was this checkpoint written by "
                                  "an older version or by hand?)")

    weights_file = path / WEIGHTS_FILE
    expected = metadata.get("weights_sha256")
    if verify_digest and expected is not None:
        actual = _sha256(weights_file)
        if actual != expected:
            raise CheckpointError(f"{weights_file}: sha256 {actual} differs from {METADATA_FILE} field "
                                  f"'weights_sha256' ({expected})")
    with torch.device("meta"):
        model = LanaModel(config)
    reference = model.state_dict()
    try:
        with safe_open(str(weights_file), framework="pt", device="cpu") as f:   # safetensors never unpickles
            header = {}
            for name in f.keys():
                sl = f.get_slice(name)
                header[name] = (tuple(sl.get_shape()), sl.get_dtype())
            _check_header(header, reference, weights_file)   # names, shapes, dtypes: before any data is read
            state = {name: f.get_tensor(name) for name in reference}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        with open(weights_file, "rb") as f:
            head = f.read(2)
        if head == b"PK" or head[:1] == b"\x80":   # torch.save's zip archive, or a bare pickle
            raise CheckpointError(
                f"{weights_file}: this is a pickle (torch.save) file, not safetensors; it was not loaded, since "
                "unpickling can run arbitrary code. Convert it where you trust it: "
                "safetensors.torch.save_file(torch.load(f, weights_only=True), 'model.safetensors')") from None
        raise CheckpointError(f"{weights_file}: unreadable safetensors file: {exc}") from None
    for name, ref in reference.items():
        tensor = state[name]
        if tensor.dtype != ref.dtype:
            state[name] = tensor = tensor.to(ref.dtype)
        if not torch.isfinite(tensor).all():
            raise CheckpointError(f"{weights_file}: tensor {name!r} holds NaN or inf "
                                  f"({int((~torch.isfinite(tensor)).sum())} of {tensor.numel()} values)")

    # The model was built on the meta device (no wasted initialisation); assign the loaded tensors.
    model.load_state_dict(state, strict=True, assign=True)
    model.to(device)
    model.eval()
    return model, vocab, metadata
