"""lana_explain: explainability toolkit for LANA, the language-capable navigator (Wang et al., CVPR 2023)."""
__version__ = "0.1.0"

from .errors import (CheckpointError, ConfigError, DataError, FeatureError, LanaExplainError,  # noqa: F401
                     UnknownScanError, UnknownViewpointError, WorldError)


def __getattr__(name: str):
    """`lana_explain.explore(...)`: the widgets (ipywidgets, matplotlib) are imported only when asked for."""
    if name == "explore":
        from .widgets import explore

        return explore
    raise AttributeError(f"module 'lana_explain' has no attribute {name!r}")
