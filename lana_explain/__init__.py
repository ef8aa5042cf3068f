"""lana_explain: explainability toolkit for LANA, the language-capable navigator (Wang et al., CVPR 2023)."""
__version__ = "0.1.0"

from .errors import (CheckpointError, ConfigError, DataError, FeatureError, LanaExplainError,  # noqa: F401
                     UnknownScanError, UnknownViewpointError, WorldError)
