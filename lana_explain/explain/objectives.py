"""What an attribution explains (its objective): names only, no torch, so that the command line can offer them
without loading the model's libraries. `attribution.objective_values` computes them."""
from __future__ import annotations

__all__ = ["OBJECTIVES"]

#: what an attribution over words or views explains, for the chosen output c (`objective_values`):
#: its logit; its probability p(c); the contrast with the runner-up, logit(c) - logit(second best);
#: the contrast with the reference action, logit(c) - logit(the candidate on a shortest path to the goal)
OBJECTIVES = ("logit", "prob", "contrast:runner_up", "contrast:reference")
