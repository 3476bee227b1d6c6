"""The case framework: parameters, units, results folders, the case registry, sweeps over processes and MPI ranks."""
