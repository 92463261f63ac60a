"""Scene files to LIGGGHTS runs: validation, deck rendering, execution, run folders."""
