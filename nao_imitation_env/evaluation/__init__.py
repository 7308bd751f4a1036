"""Evaluation: metrics per episode, sweeps (journal; local and Ray backends), report.json /
report.md, plots and videos.

Submodules import MuJoCo, matplotlib or imageio; import them where needed
(``from nao_imitation_env.evaluation.metrics import EpisodeMetrics``) so this package stays cheap.
"""
