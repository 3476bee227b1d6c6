"""Independent references: exact solutions and the scipy solve_bvp implementation of the rod equations."""
