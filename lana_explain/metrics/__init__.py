"""Navigation (NE, SR, OSR, SPL, TL, nDTW, SDTW, CLS) and language (BLEU, METEOR, ROUGE-L, CIDEr, SPICE)
metrics, and scoring of R2R results files.

Conventions follow the LANA-VLN evaluator; each is documented, with its source, in `navigation`.
"""
from .language import (
    LANGUAGE_KEYS, ExternalToolError, JavaNotFoundError, find_java, language_metrics, ptb_tokenize,
    spice_status,
)
from .navigation import (
    SUCCESS_DISTANCE, NavScores, aggregate_navigation, cls, collapse_repeats, dtw, nav_error,
    navigation_metrics, ndtw, oracle_error, path_length, sdtw, spl, trajectory_length,
)
from .results import load_results_file, parse_results, score_results

__all__ = [
    "SUCCESS_DISTANCE", "NavScores", "navigation_metrics", "aggregate_navigation", "nav_error",
    "oracle_error", "spl", "trajectory_length", "path_length", "dtw", "ndtw", "sdtw", "cls",
    "collapse_repeats",
    "LANGUAGE_KEYS", "language_metrics", "ptb_tokenize", "spice_status", "find_java",
    "ExternalToolError", "JavaNotFoundError",
    "score_results", "load_results_file", "parse_results",
]
