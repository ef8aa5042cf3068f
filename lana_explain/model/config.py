"""LanaConfig: the sizes of a LANA network (§3.1), their checks, presets and JSON form."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

from ..errors import ConfigError

__all__ = ["LanaConfig", "CONFIG_FORMAT"]

CONFIG_FORMAT = "lana_explain.config/1"

# Upper bounds, checked before anything is built (a config.json asking for 20,000 layers is refused at once).
_CONFIG_MAX = {"vocab_size": 1_000_000, "view_dim": 65_536, "angle_dim": 64, "d_model": 8_192, "n_heads": 256,
               "n_layers": 64, "d_ff": 65_536, "max_words": 4_096, "max_steps": 4_096, "route_end_positions": 64}
_MAX_PARAMETERS = 2_000_000_000

@dataclass
class LanaConfig:
    """Sizes of a LANA network. ``paper()`` is §3.1's model, ``tiny()`` trains on a laptop CPU."""

    vocab_size: int
    view_dim: int = 512          # D_v
    angle_dim: int = 4           # (cos h, sin h, cos e, sin e)
    d_model: int = 768           # d
    n_heads: int = 12
    n_language_encoder_layers: int = 9   # E^l
    n_route_encoder_layers: int = 1      # E^r (self-attention layers after the route-state cross-attention)
    n_route_decoder_layers: int = 4      # D^r
    n_language_decoder_layers: int = 4   # D^l
    d_ff: int = 3072
    max_words: int = 80          # positions of the word embedding (instruction length incl. BOS/EOS)
    max_steps: int = 16          # step embedding τ^t covers t = 0..max_steps-1 (later steps saturate)
    route_end_positions: int = 0  # D^l's embedding of a route state's distance from the newest (0 = none)
    dropout: float = 0.1         # on embeddings and residual branches
    attention_dropout: float = 0.0   # on attention weights (off by default: costly on CPU, little gain)
    pad_id: int = 0
    bos_id: int = 2
    eos_id: int = 3

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("dropout", "attention_dropout"):
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
                    raise ConfigError(f"LanaConfig field {f.name!r} must be a number in [0, 1), got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"LanaConfig field {f.name!r} must be an integer, got {value!r}")
            minimum = 0 if f.name.endswith("_id") or f.name == "route_end_positions" else 1
            if value < minimum:
                raise ConfigError(f"LanaConfig field {f.name!r} must be >= {minimum}, got {value}")
            maximum = _CONFIG_MAX.get(f.name, _CONFIG_MAX["n_layers"] if f.name.endswith("_layers") else None)
            if maximum is not None and value > maximum:
                raise ConfigError(f"LanaConfig field {f.name!r} must be <= {maximum:,}, got {value:,}")
        if self.d_model % self.n_heads:
            raise ConfigError(f"LanaConfig field 'd_model' ({self.d_model}) must be divisible by "
                              f"'n_heads' ({self.n_heads})")
        for name in ("pad_id", "bos_id", "eos_id"):
            if getattr(self, name) >= self.vocab_size:
                raise ConfigError(f"LanaConfig field {name!r} ({getattr(self, name)}) must be < "
                                  f"vocab_size ({self.vocab_size})")
        if len({self.pad_id, self.bos_id, self.eos_id}) != 3:
            raise ConfigError("LanaConfig fields 'pad_id', 'bos_id', 'eos_id' must be distinct")
        if self.estimated_parameters() > _MAX_PARAMETERS:
            raise ConfigError(f"LanaConfig describes about {self.estimated_parameters():,} parameters, more than "
                              f"the {_MAX_PARAMETERS:,} this toolkit builds (the paper's model has ~143 M)")

    def estimated_parameters(self) -> int:
        """Parameter count from the sizes alone (within a few %), checked before anything is built."""
        d, ff = self.d_model, self.d_ff
        layer = 4 * d * d + 2 * d * ff                       # self-attention + FFN
        stacks = (self.n_language_encoder_layers + self.n_route_encoder_layers + 1) * layer
        stacks += (self.n_route_decoder_layers + self.n_language_decoder_layers) * (layer + 4 * d * d)
        embeddings = 2 * self.vocab_size * d + (self.view_dim + self.angle_dim + self.max_words + self.max_steps) * d
        return stacks + embeddings

    @classmethod
    def paper(cls, vocab_size: int, view_dim: int = 512, **overrides: Any) -> "LanaConfig":
        """§3.1: d=768, 12 heads, E^l 9 layers, E^r 1, D^r 4, D^l 4, FFN 3072 (≈ LANA_mt's 143 M)."""
        return cls(vocab_size=vocab_size, view_dim=view_dim, **overrides)

    @classmethod
    def tiny(cls, vocab_size: int, view_dim: int = 512, **overrides: Any) -> "LanaConfig":
        """A CPU-trainable LANA: d=128, 4 heads, E^l 2, E^r 1, D^r 2, D^l 2, FFN 512 (≈ 1.83 M + 257 per word).

        Same topology as the paper (every attention kind present, so explanations look the same), but
        ~80x fewer parameters: toy-house instructions use a vocabulary of a few hundred words and
        ~10k instructions, which a ~2 M parameter model fits without over-fitting. Cost is dominated
        by D^r over the K=36 observation tokens: one joint IF+IG step (batch 32, 6 actions, 30 words,
        forward+backward+AdamW) measured 0.55-0.7 s on 2 CPU cores, i.e. ~3-4 min per epoch of 10k
        instructions for LANA_mt. d=160-192 costs ~1.5x; below d=128 the 4 heads get 32-d or less.
        """
        base = dict(d_model=128, n_heads=4, n_language_encoder_layers=2, n_route_encoder_layers=1,
                    n_route_decoder_layers=2, n_language_decoder_layers=2, d_ff=512, dropout=0.1)
        base.update(overrides)
        return cls(vocab_size=vocab_size, view_dim=view_dim, **base)

    def to_dict(self) -> dict:
        return {"format": CONFIG_FORMAT, **asdict(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "config") -> "LanaConfig":
        """Inverse of ``to_dict``; raises ConfigError naming ``source`` and the offending field."""
        if not isinstance(d, Mapping):
            raise ConfigError(f"{source}: expected a JSON object, got {type(d).__name__}")
        d = dict(d)
        fmt = d.pop("format", CONFIG_FORMAT)
        if fmt != CONFIG_FORMAT:
            raise ConfigError(f"{source}: field 'format' is {fmt!r}, expected {CONFIG_FORMAT!r}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"{source}: unknown field {unknown[0]!r}")
        if "vocab_size" not in d:
            raise ConfigError(f"{source}: missing field 'vocab_size'")
        try:
            return cls(**d)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
