"""The LANA agent: `follow` (steppable batched rollouts), `describe` (route -> words), training, evaluation."""
from .agent import RECIPES, SHIPPED_AGENTS, LanaAgent, load_agent, shipped_agent_dir
from .describe import Description, describe_states, path_observations, route_states, routes_states
from .follow import STOP, FollowResult, FollowRollout, StepOutput
from .observation import Observation, observe

__all__ = ["LanaAgent", "load_agent", "RECIPES", "SHIPPED_AGENTS", "shipped_agent_dir", "FollowRollout",
           "FollowResult", "StepOutput", "STOP", "Description", "describe_states", "path_observations",
           "route_states", "routes_states", "Observation", "observe"]
