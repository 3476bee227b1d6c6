"""The thread on a moving belt, followed in time (quasi-static dynamics, PETSc TS).

* :mod:`.simulation`: :class:`BeltSimulation`, the scene and its time loop;
* :mod:`.contact`: :class:`GluedContact`, the contact model (modes, event functions, events);
* :mod:`.geometry`: :class:`ThreadGeometry`, shape queries and remaps on nodal values;
* :mod:`.observers`: :class:`Recorder` (records and checks), :class:`PatternDetector`;
* :mod:`.options`: :class:`BeltOptions`, :class:`BeltEvent`, :class:`BeltRun`.

The results folder of a run is written by :mod:`solver.rod.scenes.belt_io`.
"""
from solver.rod.scenes.belt.contact import GluedContact
from solver.rod.scenes.belt.geometry import ThreadGeometry
from solver.rod.scenes.belt.observers import PatternDetector, Recorder
from solver.rod.scenes.belt.options import BELT_PATTERNS, EVENT_KINDS, STATUSES, BeltEvent, BeltOptions, BeltRun
from solver.rod.scenes.belt.simulation import BeltSimulation, BeltSpeed

__all__ = ["BELT_PATTERNS", "EVENT_KINDS", "STATUSES", "BeltEvent", "BeltOptions", "BeltRun", "BeltSimulation",
           "BeltSpeed", "GluedContact", "PatternDetector", "Recorder", "ThreadGeometry"]
