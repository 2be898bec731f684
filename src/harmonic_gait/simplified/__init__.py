"""The simplified model: linear inverted pendulum, harmonic fit, gait comparison.

Where a gait's initial parameters come from (docs/method.md section 9): the pendulum walk
with the ZMP planned on the footholds (:mod:`.lipm`), the least-squares fit of harmonic
elements to it (:mod:`.fit`) and the side-by-side simulation of several gaits
(:mod:`.compare`).
"""
