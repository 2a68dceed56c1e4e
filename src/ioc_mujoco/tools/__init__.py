"""Front ends built on the API: sweeps, the gain tuner, the benchmark, plots and the replay of
a run's MCAP log into Rerun."""
