"""Studies built on the scenes and on the geometrical model: what takes more than one solve.

* :mod:`solver.studies.uc_curve`       U_c(H) by continuation of the steady coil in H;
* :mod:`solver.studies.dragged_sweep`  the dragged branch in V with its profiles and meander runs;
* :mod:`solver.studies.kappa`          the curvature law from belt runs (made by :mod:`~solver.studies.kappa_runs`);
* :mod:`solver.studies.ramp`           belt-speed ramps (hysteresis, the phase diagram);
* :mod:`solver.studies.gm_check`       the geometrical model's thresholds against the rod's;
* :mod:`solver.studies.stitch`         SI stitch prediction: the coil, thin ice, the forward answer;
  :mod:`~solver.studies.stitch_table` the GM's sweeps, :mod:`~solver.studies.stitch_design` the
  inverse question, :mod:`~solver.studies.stitch_run` one ``stitch`` run,
  :mod:`~solver.studies.stitch_params` the stitch cases' parameters.
"""
