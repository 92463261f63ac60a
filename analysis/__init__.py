"""Theory and analysis of cyclic bulldozing: Coulomb wedges, dumps to HDF5, convection, diffusion."""
