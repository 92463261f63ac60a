"""Pictures of a run and of the theory: matplotlib figures, VTK files for ParaView, renderings."""
