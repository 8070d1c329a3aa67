# No experiment logger (metrics.json, history.csv and checkpoints are still written).
