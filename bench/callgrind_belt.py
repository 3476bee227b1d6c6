"""Instruction counts (valgrind callgrind) of the belt loop: costs that the machine's load does not change.

Run under valgrind from the project root, one configuration a process::

    PYTHONPATH=. valgrind --tool=callgrind --collect-atstart=no --toggle-collect=qsort_r \\
        --callgrind-out-file=/tmp/cg.out .venv/bin/python bench/callgrind_belt.py '{"linear_solver": "sparse"}' 2e-6
    grep totals /tmp/cg.out

The belt loop (``BeltSimulation.run`` without the final classification, which imports and
JIT-loads numba) runs inside the comparison callback of libc's ``qsort`` on a two-element
array (glibc's ``qsort`` is ``qsort_r``; ``bsearch`` is inlined and cannot be toggled), so
that ``--toggle-collect=qsort_r`` counts the loop's instructions alone (the steps and the
scene's Python between them); the script prints the run's steps and periods. About 10
minutes a run (valgrind is some 50 times slower).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def main():
    import bench_ts as B

    from solver.rod.model import Thread
    from solver.rod.problem import Discretisation
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltSimulation

    kw = json.loads(sys.argv[1])
    tol = float(sys.argv[2])
    v = float(sys.argv[3]) if len(sys.argv) > 3 else 0.9
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    cmp_t = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)
    libc.qsort.restype = None
    libc.qsort.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t, cmp_t]
    real_run, real_finish = BeltSimulation.run, BeltSimulation._finish

    def run(self, *a, **k):
        box = {}

        def stub(sim, *args):
            box["args"] = args

        def body(p, q):
            if box:                             # one comparison of two elements; once in any case
                return 0
            box["ran"] = True
            BeltSimulation._finish = stub
            try:
                real_run(self, *a, **k)
            except BaseException as e:          # noqa: BLE001 (a ctypes callback cannot raise)
                box["error"] = e
            finally:
                BeltSimulation._finish = real_finish
            return 0
        base = (ctypes.c_int * 2)(0, 1)
        libc.qsort(base, 2, ctypes.sizeof(ctypes.c_int), cmp_t(body))
        if "error" in box:
            raise box["error"]
        return real_finish(self, *box["args"])
    BeltSimulation.run = run
    ref = belt_io.prepare(Thread(H=1.0, a0=0.05, U0=0.05), Discretisation(n_cells=40, degree=3))
    r = B.belt_run(ref, v, tol, kw)
    print("RESULT " + json.dumps({k: r[k] for k in ("freq", "steps", "periods", "newton", "jacobians",
                                                     "factorizations", "residuals")}))


if __name__ == "__main__":
    main()
