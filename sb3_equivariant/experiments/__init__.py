"""Multi-seed experiments on top of rl_zoo3: comparison of arms, statistics over seeds, plots, generalisation."""
