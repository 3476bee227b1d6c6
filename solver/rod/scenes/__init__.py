"""The rod's scenes, each composing the rod core (:mod:`solver.rod.problem`).

Steady coiling on a plate, the thread dragged by a belt, its linear stability and the onset
of meandering, the vertical stretching thread, and the thread laid on a moving belt in time.
"""
