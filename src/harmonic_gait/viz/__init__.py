"""Figures and videos: the gait's figures, simulation figures, kinematic replays.

:mod:`.plotting` (paper Figs. 7 and 9, footprints, joint angles), :mod:`.sim_plots`
(foot loads, ZMP paths, simulation video) and :mod:`.render` (MuJoCo replays and stills).
Reads what the earlier stages produce; nothing earlier imports it.
"""
