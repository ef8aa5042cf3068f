"""explain: the Explainer and what it computes — per-step reports, attention views, Captum attributions,
faithfulness and plausibility, failure tags, agent comparison, batch runs — returned as ExplainedEpisode.

The names below are imported on first use (PEP 562), so that a light module of the package (e.g.
`objectives`, which the command line's parser reads) does not load torch and Captum."""
from __future__ import annotations

import importlib

#: exported name -> the module that defines it
_EXPORTS = {
    "list_methods": "attribution", "register_method": "attribution",
    **{n: "episode" for n in ("SCHEMA_VERSION", "AgentInfo", "Attribution", "AttentionView", "Candidate", "EpisodeInfo",
                              "ExplainedEpisode", "FailureTag", "Report", "StepRecord")},
    "ExplainSettings": "explainer", "Explainer": "explainer", "ExplanationRun": "explainer",
    "TAG_KINDS": "failures", "histogram": "failures", "tag_trajectory": "failures",
}

__all__ = ["Explainer", "ExplanationRun", "ExplainSettings", "ExplainedEpisode", "StepRecord", "Candidate",
           "Report", "AttentionView", "Attribution", "FailureTag", "AgentInfo", "EpisodeInfo", "SCHEMA_VERSION",
           "list_methods", "register_method", "TAG_KINDS", "histogram", "tag_trajectory"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
