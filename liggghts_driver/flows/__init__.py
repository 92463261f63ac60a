"""Flows that join a run to its analysis: the only driver code that imports `analysis`.

postprocess: ingest, analysis and figures after a run; calibrate: the macroscopic angles of a
packing; reproduce: the reproduction studies (`studies/*.toml`) and their report.
"""
