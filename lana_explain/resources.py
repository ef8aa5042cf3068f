"""Memory budget: estimate before large work, cut the chunk to fit, refuse clearly instead of swapping.

The budget is `LANA_EXPLAIN_MEMORY_MB` (megabytes) when set, else half of the memory the system reports
available (`MemAvailable` in /proc/meminfo) when asked. Three places consult it:

- attribution (`explain.attribution.attribute`): the bytes autograd keeps for one interpolation point are
  counted on the forward that also gives F at the input and the baseline (`saved_bytes_and_output`, two
  rows, halved); Captum's `internal_batch_size` is cut so that a chunk fits, and a point that alone does
  not fit is a `ResourceError`;
- batch explanation (`Explainer.run_batch`, `explain --batch-size`): the recorded attention and reports of
  a batch, estimated from the model's shapes (`explained_episode_bytes`), must fit;
- HDF5 view features: the read cache keeps at most the budget (least recently used arrays go first).
"""
from __future__ import annotations

import os
import warnings
from typing import Callable

import torch

from .errors import LanaExplainError

__all__ = ["ResourceError", "MemoryBudgetWarning", "MEMORY_ENV", "memory_budget_mb", "available_memory_mb",
           "saved_bytes_per_row", "saved_bytes_and_output", "rows_that_fit", "check_fits", "explained_episode_bytes"]

MEMORY_ENV = "LANA_EXPLAIN_MEMORY_MB"
MB = 2 ** 20


class ResourceError(LanaExplainError, MemoryError):
    """Work that would not fit the memory budget (names what, how much it needs, and the budget)."""


class MemoryBudgetWarning(UserWarning):
    """Work cut into smaller chunks to fit the memory budget (results unchanged)."""


def available_memory_mb() -> float:
    """What the system reports available now (MemAvailable), or total RAM where /proc is absent."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / MB
    except (ValueError, OSError, AttributeError):
        return 4096.0


def memory_budget_mb() -> float:
    """`LANA_EXPLAIN_MEMORY_MB` if set (a positive number), else half of the available memory."""
    raw = os.environ.get(MEMORY_ENV)
    if raw is None or not raw.strip():
        return 0.5 * available_memory_mb()
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise ResourceError(f"environment variable {MEMORY_ENV}={raw!r}: expected a positive number of megabytes")
    return value


def saved_bytes_per_row(forward: Callable[..., torch.Tensor], inputs: torch.Tensor, args: tuple,
                        model: torch.nn.Module | None = None) -> int:
    """Bytes autograd keeps for backward in one forward of `inputs` (one row), plus its output.

    Counted with `torch.autograd.graph.saved_tensors_hooks` (each saved tensor once, by storage; the
    parameters of `model` left out: a chunk shares them), which is what a chunk of rows multiplies: a
    batched forward keeps the same tensors with a larger batch.
    """
    return saved_bytes_and_output(forward, inputs, args, model)[0]


def saved_bytes_and_output(forward: Callable[..., torch.Tensor], inputs: torch.Tensor, args: tuple,
                           model: torch.nn.Module | None = None) -> tuple[int, torch.Tensor]:
    """`saved_bytes_per_row`'s count for all rows of `inputs` together, and the forward's output (detached):
    a caller that needs F(inputs) anyway gets the memory estimate from the same forward."""
    seen: set[tuple[int, int]] = set()
    if model is not None:
        seen.update((q.untyped_storage().data_ptr(), q.untyped_storage().nbytes()) for q in model.parameters())
    total = 0

    def pack(t: torch.Tensor):
        nonlocal total
        key = (t.untyped_storage().data_ptr(), t.untyped_storage().nbytes())
        if key not in seen:
            seen.add(key)
            total += t.untyped_storage().nbytes()
        return t

    with torch.enable_grad(), torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        x = inputs.detach().float().requires_grad_() if inputs.is_floating_point() else inputs
        out = forward(x, *args)
    return total + out.numel() * out.element_size(), out.detach()


# Backward needs gradient buffers beside the saved activations: at paper size, an IG chunk's first-run
# resident growth was 37 MB per interpolation point against 29.8 MB saved (1.24x; benchmarks/README.md).
BACKWARD_FACTOR = 1.5


def rows_that_fit(bytes_per_row: int, wanted: int, what: str, budget_mb: float | None = None) -> int:
    """The largest chunk <= `wanted` whose rows (forward and backward) fit the budget; ResourceError if
    one row does not."""
    budget = (memory_budget_mb() if budget_mb is None else budget_mb) * MB
    bytes_per_row = int(bytes_per_row * BACKWARD_FACTOR)
    rows = int(budget // max(bytes_per_row, 1))
    if rows < 1:
        raise ResourceError(f"{what}: one row needs about {bytes_per_row / MB:.1f} MB, more than the memory budget "
                            f"of {budget / MB:.1f} MB ({_budget_source()})")
    if rows < wanted:
        warnings.warn(f"{what}: {wanted} rows at a time would need about {wanted * bytes_per_row / MB:.1f} MB; "
                      f"running {rows} at a time to stay within {budget / MB:.1f} MB ({_budget_source()})",
                      MemoryBudgetWarning, stacklevel=3)
    return max(1, min(wanted, rows))


def check_fits(what: str, need_bytes: float, advice: str, budget_mb: float | None = None) -> None:
    """ResourceError naming `what`, its estimate and the budget when the estimate does not fit."""
    budget = (memory_budget_mb() if budget_mb is None else budget_mb) * MB
    if need_bytes > budget:
        raise ResourceError(f"{what} needs about {need_bytes / MB:.0f} MB, more than the memory budget of "
                            f"{budget / MB:.0f} MB ({_budget_source()}): {advice}")


def explained_episode_bytes(cfg, max_actions: int, words: int, attention: bool, report_words: int,
                            full_attention: bool = True) -> int:
    """Upper estimate of one ExplainedEpisode's arrays (float32) for a model config `cfg`.

    Per step t <= max_actions+1: the candidate list, D^r's cross (heads, S, L) and self (heads, S, S)
    maps per layer, E^r's action attention (heads, K, 36), and a report of `report_words` words with its
    D^l attention over t steps (per layer and head with `full_attention`). Without `full_attention` the
    views are what an explanation keeps by default (`attention.compact_view`): head means, and of the
    self-attention maps the action tokens' rows only (at most 17: 16 candidates and STOP)."""
    steps = max_actions + 1
    k = 36 + 16                   # observation tokens: 36 views and up to 16 candidates
    actions = 17                  # the action tokens' rows: candidates and STOP
    layers, heads = cfg.n_route_decoder_layers, cfg.n_heads
    h = heads if full_attention else 1
    total = 4 * cfg.n_language_encoder_layers * h * words * words if attention else 0
    for t in range(1, steps + 1):
        s = (t - 1) + k + 1
        total += 4 * 64           # candidates, probabilities, scalars
        if attention:
            rows = s if full_attention else actions
            total += 4 * h * (layers * (s * words + 2 * rows * s) + k * 36)
        total += 4 * report_words * (2 + t + (cfg.n_language_decoder_layers * heads * t
                                              if attention and full_attention else 0))
    return total


#: an ExplainedEpisode's line of episodes.jsonl against `explained_episode_bytes` (its arrays as float32,
#: for the longest episode and instruction): the arrays are stored compressed, as float16 where they are
#: (the default views), beside the labels and the text. Measured on toy val_unseen episodes of the shipped
#: LANA_mt (2026-12-20): at most 0.26 (default views, 16 episodes) and 0.47 (full_attention, 4 episodes);
#: tests/test_resources.py measures it again
RECORD_TEXT_FACTOR = 1
#: what a record holds besides its arrays, as JSON text: per step up to 16 candidates of about 210
#: characters each and the step's scalars; per episode its instruction, agent, metrics, tags and settings
#: (measured 2026-12-20: a step's candidates took 1.7 KB for 8 of them, a record without attention or
#: reports 9.7 KB)
RECORD_TEXT_BYTES_PER_STEP, RECORD_TEXT_BYTES = 16 * 256 + 512, 8192


def record_file_bytes(cfg, max_actions: int, words: int, attention: bool, report_words: int,
                      full_attention: bool = False) -> int:
    """Upper estimate of one record's bytes on disk: its arrays (`explained_episode_bytes` x
    RECORD_TEXT_FACTOR) and its text (`RECORD_TEXT_BYTES_PER_STEP` a step, `RECORD_TEXT_BYTES`)."""
    arrays = RECORD_TEXT_FACTOR * explained_episode_bytes(cfg, max_actions, words, attention, report_words,
                                                          full_attention)
    return arrays + (max_actions + 1) * RECORD_TEXT_BYTES_PER_STEP + RECORD_TEXT_BYTES


def _budget_source() -> str:
    return f"set by {MEMORY_ENV}" if os.environ.get(MEMORY_ENV, "").strip() else \
        f"half of the available memory; set {MEMORY_ENV} to change it"
