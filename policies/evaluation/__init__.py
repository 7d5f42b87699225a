"""Evaluation: episodes in-process or over MAVLink, their statistics, the figures, the timing runs."""
