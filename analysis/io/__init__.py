"""Reading and writing run data: LIGGGHTS dumps, H5MD trajectories, the analysis store."""
