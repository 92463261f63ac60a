"""Theory and analysis of cyclic bulldozing: Coulomb wedges, dumps to HDF5, convection, diffusion."""

from .loaders import load  # noqa: F401  (notebooks: `analysis.load(path)`)
