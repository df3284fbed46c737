"""The hexacopter simulator: parameters, plants, disturbances, noise, integrator."""
