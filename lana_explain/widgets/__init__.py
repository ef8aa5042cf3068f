"""widgets: ipywidgets apps composed from viz figures; on-demand work goes through the Explainer.

- `StepExplorer(ep, world, explainer=None)`, `StepExplorer.live(explainer, episode)`: one episode step by step.
- `explore(agent="mt", episode=None, world=None, **explainer_options)`: explain an episode and explore it.
"""
from .explorer import StepExplorer

__all__ = ["StepExplorer"]
