"""Figures and videos: the gait's figures, simulation figures, kinematic replays.

:mod:`.plotting` (paper Figs. 7 and 9, footprints, joint angles, and the layout helpers
every figure of the package uses), :mod:`.sim_plots` (foot loads, ZMP paths, simulation
video), :mod:`.render` (MuJoCo replays and stills, seen by the cameras of
:mod:`.camera`) and :mod:`.progress` (progress bars that show on a terminal only).
Reads what the earlier stages produce; nothing earlier imports it.
"""
