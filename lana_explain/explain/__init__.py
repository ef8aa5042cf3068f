"""explain: the Explainer and what it computes — per-step reports, attention views, Captum attributions,
faithfulness and plausibility, failure tags, agent comparison, batch runs — returned as ExplainedEpisode."""
from .attribution import list_methods, register_method
from .episode import (SCHEMA_VERSION, AgentInfo, Attribution, AttentionView, Candidate, EpisodeInfo,
                      ExplainedEpisode, FailureTag, Report, StepRecord)
from .explainer import ExplainSettings, Explainer, ExplanationRun
from .failures import TAG_KINDS, histogram, tag_trajectory

__all__ = ["Explainer", "ExplanationRun", "ExplainSettings", "ExplainedEpisode", "StepRecord", "Candidate",
           "Report", "AttentionView", "Attribution", "FailureTag", "AgentInfo", "EpisodeInfo", "SCHEMA_VERSION",
           "list_methods", "register_method", "TAG_KINDS", "histogram", "tag_trajectory"]
