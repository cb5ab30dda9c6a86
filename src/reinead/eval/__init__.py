"""Evaluation: defenders against attacks on held-out scenes, as tables and figures."""
