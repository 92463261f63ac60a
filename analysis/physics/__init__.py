"""Physics of a run: pure functions over arrays and DataFrames, in SI units."""
