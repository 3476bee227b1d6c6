"""Tool paths: a nozzle that follows a printer's path over a fixed substrate (issue "tool path").

* :mod:`~solver.studies.toolpath.geometry`: moves (lines, arcs) in SI and the path's corners;
* :mod:`~solver.studies.toolpath.gcode`: the G-code reader (the subset, what is skipped or refused);
* :mod:`~solver.studies.toolpath.builtin`: built-in paths (``--path line:...``, ``circle``, ``zigzag``);
* :mod:`~solver.studies.toolpath.laying`: the laying models' interface and the measurements
  that follow from a laid trace (corners: overshoot, settling);
* :mod:`~solver.studies.toolpath.gm_laying`: the geometrical model as a laying model
  (:mod:`solver.gm.path` integrates it along the path);
* :mod:`~solver.studies.toolpath.gm_studies`: the checks the README quotes (circles, corners
  at chosen phases, speed ramps);
* :mod:`~solver.studies.toolpath.run`: what the ``path`` case runs (reading, laying, tables);
* :mod:`~solver.studies.toolpath.design`: feed rates for a wanted stitch (``stitch --path``).
"""
