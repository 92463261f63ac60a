"""Theory and analysis of cyclic bulldozing: Coulomb wedges, dumps to HDF5, convection, diffusion.

    run = analysis.load("runs/demo/demo.h5")        # frames and series (analysis.io.h5md.Run)
    stored = analysis.read_analysis("runs/demo/demo.h5")   # what `embankment analyze` stored

io/       dumps, H5MD files, ingest, the /analysis store
physics/  Coulomb wedge theory and the measures of a run (convection, diffusion, surface, ...)
compute   the whole analysis of one run; metrics: its JSON summary
views/    figures, VTK export and off-screen pictures; reports/: the reproduction report
"""

from .io.h5md import load  # noqa: F401
from .io.store import read_analysis  # noqa: F401
