"""`manet-mesh study`: a grid of run options times repetitions, run in parallel where that is
honest, tabulated per run (runs.csv) and per grid cell with intervals (summary.csv)."""
