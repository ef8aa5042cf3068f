"""viz: matplotlib figures and the meshcat 3D scene, drawn from ExplainedEpisodes (and world graphs and
scenes) only — nothing here runs the model.

Every figure function takes an optional ``ax`` (or ``axes``), returns the Figure and never calls
``plt.show()``; `save_figure` writes PNG/PDF/SVG deterministically.
"""
from .charts import draw_deletion_curves, draw_failure_histogram, draw_faithfulness, draw_paired
from .compare import draw_comparison
from .diagnostics import draw_cycle_consistency, draw_skill_probes, draw_skill_success, draw_token_ablations
from .matrices import draw_attention, draw_attribution, draw_report_attention
from .scene3d import Scene3D, scene3d
from .step import draw_candidates, draw_instruction, draw_report, draw_step_panel, score_keys, word_scores
from .strip import draw_step_strip, report_segments
from .style import COLUMN_WIDTH, PALETTE, TEXT_WIDTH, figure_style, save_all, save_figure
from .topdown import draw_episode_map, draw_topdown

__all__ = ["draw_topdown", "draw_episode_map", "draw_candidates", "draw_instruction", "draw_report",
           "draw_step_panel", "word_scores", "score_keys", "draw_step_strip", "report_segments", "draw_attention",
           "draw_report_attention", "draw_attribution", "draw_faithfulness", "draw_deletion_curves", "draw_paired",
           "draw_failure_histogram", "draw_comparison", "scene3d", "Scene3D", "save_figure", "save_all",
           "figure_style", "PALETTE", "COLUMN_WIDTH", "TEXT_WIDTH", "draw_token_ablations", "draw_skill_probes",
           "draw_skill_success", "draw_cycle_consistency"]
