"""The reports: records of evaluations, the thesis's tables as specifications, their cells,
statistics, figures, the headline and the claims page. Reads results; runs nothing."""
