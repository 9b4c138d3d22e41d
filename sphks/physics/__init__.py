"""Physics terms of the SPH equations: kernels, equation of state, density, viscosity, walls."""
