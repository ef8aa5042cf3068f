"""LanaAgent: one trained LANA model with its vocabulary and identity, ready to follow and describe."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import torch
from tqdm.auto import tqdm

from ..data.episodes import Episode
from ..arguments import check_device
from ..errors import CheckpointError
from ..world.world import World
from .describe import Description, describe_states, path_observations, routes_states
from .follow import FollowResult, FollowRollout

__all__ = ["LanaAgent", "load_agent", "SHIPPED_AGENTS", "RECIPES", "shipped_agent_dir"]

#: recipe -> the tasks its agent is for. The paper's LANA_mt and LANA_st (§4) fine-tune from one shared
#: joint pre-training (`pretrain`, IG:IF 4:1); `scratch-*` train one task from a fresh model (the
#: paper's single-task baselines). See agent/train.py.
RECIPES = {"mt": ("follow", "describe"), "st-follower": ("follow",), "st-speaker": ("describe",),
           "pretrain": ("follow", "describe"), "scratch-follower": ("follow",), "scratch-speaker": ("describe",)}
SHIPPED_AGENTS = ("mt", "st-follower", "st-speaker")
_SHIPPED_DIR = Path(__file__).resolve().parents[1] / "agents"


def shipped_agent_dir(name: str) -> Path:
    return _SHIPPED_DIR / name


class LanaAgent:
    """A LANA model + vocabulary + identity (name, recipe, checkpoint digest, metadata)."""

    def __init__(self, model, vocab, name: str = "LANA", recipe: str = "mt", metadata: dict | None = None,
                 digest: str | None = None) -> None:
        self.model = model
        self.vocab = vocab
        self.name = name
        self.recipe = recipe
        self.metadata = dict(metadata or {})
        self.digest = digest

    @property
    def tasks(self) -> tuple[str, ...]:
        return RECIPES.get(self.recipe, ("follow", "describe"))

    def identity(self) -> dict:
        return {"name": self.name, "recipe": self.recipe, "checkpoint_digest": self.digest,
                "world": self.metadata.get("world"), "seed": self.metadata.get("seed"),
                "training_steps": self.metadata.get("training_steps"), "hesitation": self.metadata.get("hesitation")}

    def __repr__(self) -> str:
        return f"LanaAgent({self.name!r}, recipe={self.recipe!r}, vocab={len(self.vocab)})"

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def to(self, device: str | torch.device) -> "LanaAgent":
        """Move the model to `device` ("cpu", "cuda", "cuda:N"); rollouts, reports and attributions follow
        it. A CUDA device on a machine without one is a ConfigError."""
        self.model.to(check_device(device))
        return self

    def _check_features(self, world: World) -> None:
        """A world's view features must have the model's view_dim: a named FeatureError, not a matmul error."""
        from ..errors import ArgumentError
        from ..world.features import check_feature_dim

        if not isinstance(world, World):
            raise ArgumentError(f"agent {self.name}: argument 'world' must be a World, got {type(world).__name__}")
        check_feature_dim(world.features, self.model.config.view_dim, f"agent {self.name}")

    # ------------------------------------------------------------------ follow
    def start(self, world: World, episodes: Sequence[Episode], policy="greedy", seed: int | None = None,
              max_actions: int = 15, return_attention: bool = False) -> FollowRollout:
        """A steppable rollout of `episodes`; call `.step()` until `.finished`."""
        from ..arguments import require_episodes

        self._check_features(world)
        episodes = require_episodes(episodes, "episodes", f"agent {self.name}.start")
        gen = torch.Generator().manual_seed(seed) if seed is not None else None
        self.model.eval()
        return FollowRollout(self.model, self.vocab, world, episodes, max_actions=max_actions, policy=policy,
                             generator=gen, return_attention=return_attention)

    @torch.no_grad()
    def follow(self, world: World, episodes: Sequence[Episode], batch_size: int = 64, policy="greedy",
               seed: int | None = None, max_actions: int = 15, progress: bool = False,
               keep_steps: bool = True) -> list[FollowResult]:
        """Batched rollouts; trajectories in the R2R submission format (`FollowResult.to_submission`)."""
        from ..arguments import require_episodes

        self._check_features(world)
        episodes = require_episodes(episodes, "episodes", f"agent {self.name}.follow")
        out: list[FollowResult] = []
        gen = torch.Generator().manual_seed(seed) if seed is not None else None
        self.model.eval()
        bar = tqdm(total=len(episodes), desc=f"{self.name} follow", disable=not progress, leave=False)
        for i in range(0, len(episodes), batch_size):
            chunk = episodes[i:i + batch_size]
            r = FollowRollout(self.model, self.vocab, world, chunk, max_actions=max_actions, policy=policy,
                              generator=gen, keep_steps=keep_steps)
            out.extend(r.run())
            bar.update(len(chunk))
        bar.close()
        return out

    # ---------------------------------------------------------------- describe
    @torch.no_grad()
    def describe(self, world: World, routes: Sequence[Episode | tuple[str, Sequence[str], float]],
                 beam_size: int = 1, batch_size: int = 64, max_len: int | None = None,
                 progress: bool = False) -> list[Description]:
        """Describe routes given as episodes or (scan, path, heading) triples."""
        from ..arguments import require_sequence

        self._check_features(world)
        self.model.eval()
        where = f"agent {self.name}.describe"
        routes = require_sequence(routes, "routes", where, (Episode, tuple, list), "an Episode or (scan, path, heading)")
        triples = [(r.scan, r.path, r.heading) if isinstance(r, Episode) else _route_triple(r, i, where)
                   for i, r in enumerate(routes)]
        out: list[Description] = []
        bar = tqdm(total=len(triples), desc=f"{self.name} describe", disable=not progress, leave=False)
        for i in range(0, len(triples), batch_size):
            chunk = triples[i:i + batch_size]
            states = routes_states(self.model, [path_observations(world, s, p, h) for s, p, h in chunk])
            out.extend(describe_states(self.model, self.vocab, states, beam_size=beam_size, max_len=max_len))
            bar.update(len(chunk))
        bar.close()
        return out

    @torch.no_grad()
    def describe_route_so_far(self, rollout: FollowRollout, i: int = 0, beam_size: int = 1) -> Description:
        """The agent's own words for agent i's route r_1..r_t in a running rollout."""
        return describe_states(self.model, self.vocab, [rollout.route_so_far(i)], beam_size=beam_size)[0]

    # ----------------------------------------------------------------- storage
    def save(self, path: str | os.PathLike, metadata: dict | None = None, overwrite: bool = False) -> Path:
        from ..model.checkpoint import save_checkpoint

        meta = {**self.metadata, **(metadata or {}), "name": self.name, "recipe": self.recipe}
        return save_checkpoint(path, self.model, self.vocab, meta, overwrite=overwrite)

    @classmethod
    def load(cls, path: str | os.PathLike, name: str | None = None) -> "LanaAgent":
        from ..model.checkpoint import checkpoint_digest, load_checkpoint

        model, vocab, meta = load_checkpoint(path)
        return cls(model, vocab, name=name or meta.get("name", Path(path).name), recipe=meta.get("recipe", "mt"),
                   metadata=meta, digest=checkpoint_digest(path))


def load_agent(name_or_path: str | os.PathLike) -> LanaAgent:
    """`"mt"`, `"st-follower"`, `"st-speaker"` (shipped toy agents) or a checkpoint directory."""
    from ..arguments import require_path

    s = str(require_path(name_or_path, "name_or_path", "load_agent"))
    if s in SHIPPED_AGENTS:
        if Path(s).exists():
            import warnings

            warnings.warn(f"{s!r} names the shipped agent LANA_{s}; the local path {Path(s).resolve()} is not used "
                          f"(pass ./{s} to load it)", stacklevel=2)
        d = shipped_agent_dir(s)
        if not d.is_dir():
            raise CheckpointError(f"{d}: shipped agent {s!r} is missing from this install "
                                  "(produce it with `lana-explain train --ship`)")
        return LanaAgent.load(d, name=f"LANA_{s}")
    p = Path(s)
    try:
        exists = p.exists()
    except (OSError, ValueError) as exc:     # a name too long for the file system, a NUL byte
        raise CheckpointError(f"{s[:80]!r}: not a checkpoint directory ({exc.__class__.__name__}: {exc})") from None
    if not exists:
        raise CheckpointError(f"{p}: no such checkpoint (and not a shipped agent: {', '.join(SHIPPED_AGENTS)})")
    return LanaAgent.load(p)


def _route_triple(r, i: int, where: str) -> tuple[str, list[str], float]:
    """routes[i] given as (scan, path, heading): checked, or an ArgumentError naming it."""
    import math

    from ..errors import ArgumentError

    ok = (len(r) == 3 and isinstance(r[0], str) and isinstance(r[1], (list, tuple)) and r[1]
          and all(isinstance(v, str) for v in r[1]) and isinstance(r[2], (int, float)) and not isinstance(r[2], bool)
          and math.isfinite(r[2]))
    if not ok:
        raise ArgumentError(f"{where}: routes[{i}] must be an Episode or (scan: str, path: non-empty list of "
                            f"viewpoint ids, heading: finite number), got {r!r:.80}")
    return r[0], list(r[1]), float(r[2])

