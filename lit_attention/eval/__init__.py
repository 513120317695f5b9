"""Closed-loop evaluation: rollouts, metrics, visualisations and seed reports."""
