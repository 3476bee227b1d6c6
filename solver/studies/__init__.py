"""Studies built on the scenes and on the geometrical model.

The curvature-law fit, the SI stitch predictor and designer, belt-speed ramps and the
phase diagram, and the comparison of the geometrical model with the rod.
"""
