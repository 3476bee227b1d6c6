; a demo tool path for `python -m solver.case path` (README "Tool paths")
; the thread of the stitch example: U_c = 63.4 mm/s, R_c = 1.86 mm at 21.7 mm
G21 G90 G17          ; mm, absolute, XY plane
M104 S200            ; a printer's word that does not move the nozzle: skipped with a warning
G0 Z21.7             ; the fall height
G1 X60 Y0 F600       ; 10 mm/s: V/U_c = 0.16, translated coiling
G1 X60 Y60 F1680     ; a left corner, 28 mm/s: V/U_c = 0.44, alternating loops
G3 X0 Y60 R30        ; a half circle at the same speed
G1 X0 Y-60 F3000     ; 50 mm/s: V/U_c = 0.79, meanders (they settle slowly)
