"""widgets: ipywidgets apps composed from viz figures; on-demand work goes through the Explainer.

- `StepExplorer(ep, world, explainer=None)`, `StepExplorer.live(explainer, episode)`: one episode step by step.
- `CompareWidget(source, world)`: agents on one instruction, steps synchronised, divergence highlighted.
- `FailureBrowser(batch_dir, world, explainer=None)`: filter and sort a batch run, open an episode.
- `Playground(explainer, world)`: type an instruction, describe a route, what-if edits.
- `explore(agent="mt", episode=None, world=None, **explainer_options)`: explain an episode and explore it.

Figures are PNG bytes in `ipywidgets.Image` (rendered in the kernel: nothing fetched by the browser);
an exception in a callback shows in the widget's `errors` area and the widget keeps working.
"""
from __future__ import annotations

from ._common import ErrorArea
from .browser import FailureBrowser
from .compare import CompareWidget
from .explorer import StepExplorer
from .playground import EDITS, Playground, drop_landmarks, swap_left_right

__all__ = ["StepExplorer", "CompareWidget", "FailureBrowser", "Playground", "explore", "ErrorArea", "EDITS",
           "swap_left_right", "drop_landmarks"]

#: the speaker explore() pairs with a shipped agent that only follows
DEFAULT_SPEAKERS = {"st-follower": "st-speaker"}


def explore(agent="mt", episode=None, world=None, **explainer_options) -> StepExplorer:
    """Explain one episode and return its StepExplorer (the last line of a cell shows it).

    `agent`: a shipped agent's name ("mt", "st-follower") or a LanaAgent; `world`: a World (default
    the toy world); `episode`: an Episode, an index into the world's val_unseen split or an instr_id
    (default the first of val_unseen). `explainer_options` go to the Explainer (`speaker` may be a
    name too; "st-follower" gets "st-speaker" unless told otherwise)."""
    from ..agent import load_agent
    from ..data.episodes import Episode
    from ..errors import ConfigError
    from ..explain.explainer import Explainer
    from ..world import load_world

    world = load_world("toy") if world is None else world
    speaker = explainer_options.pop("speaker", DEFAULT_SPEAKERS.get(agent) if isinstance(agent, str) else None)
    agent = load_agent(agent) if isinstance(agent, str) else agent
    if isinstance(speaker, str):
        speaker = load_agent(speaker)
    if episode is None or isinstance(episode, int):
        episode = world.episodes("val_unseen")[episode or 0]
    elif isinstance(episode, str):
        episode = _find_episode(world, episode)
    elif not isinstance(episode, Episode):
        raise ConfigError(f"episode must be an Episode, an index or an instr_id, not {type(episode).__name__}")
    explainer = Explainer(agent, world, speaker=speaker, **explainer_options)
    return StepExplorer(explainer.run(episode), world, explainer)


def _find_episode(world, instr_id: str):
    from ..errors import DataError

    for split in sorted(world.splits, key=lambda s: s != "val_unseen"):    # the default split first
        for e in world.episodes(split):
            if e.instr_id == instr_id:
                return e
    raise DataError(f"world {world.name}: no episode {instr_id!r} in any split ({', '.join(world.splits)})")
