"""Evaluation: the window scorer every consumer shares (``scoring``), the baselines (``baselines``), the offline
evaluation through the live streaming core (``inputs`` -> ``bagio`` -> ``runner`` -> ``report``) and the scoring and
figures of a live demo session (``session_score``, ``session_figures``)."""
