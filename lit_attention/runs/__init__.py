"""What a command runs: a fit and its evaluation, grids, sweeps and their studies, DAgger and
the reproduction plan. Built on everything below; only the command line is above."""
