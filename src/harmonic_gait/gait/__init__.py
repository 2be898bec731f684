"""Gait: elements, the pose vector S, gait files, modules and walks, frames.

The first stages of the pipeline (docs/method.md sections 1-4): harmonic and linear
elements (:mod:`.elements`), the pose vector and foot poses (:mod:`.pose`), gait files and
presets (:mod:`.gaitfile`), motion modules and walks (:mod:`.walk`), batches of frames
(:mod:`.frames`) and the Table-1 figures measured from them (:mod:`.characteristics`).
Nothing here knows about a robot.
"""
